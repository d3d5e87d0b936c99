# The long path the paper simulates after the NASA Langley Research Center flights with the Tarot T-18.
# Local frame: north_m, east_m (m from home) and alt_m (height above home, m); anchored at home on upload.
version: 1
name: nasa-langley
settings:
  bounding_box_m: 20.0
  default_alt_m: 30.0
  speed_mps: 3.0
  acceptance_radius_m: 0.635
items:
  - {type: takeoff, alt_m: 30}
  - {type: waypoint, north_m: 0.0, east_m: 0.0, alt_m: 30}
  - {type: waypoint, north_m: 164.015, east_m: -0.019, alt_m: 30}
  - {type: waypoint, north_m: 165.642, east_m: 111.535, alt_m: 30}
  - {type: waypoint, north_m: 127.334, east_m: 165.736, alt_m: 30}
  - {type: waypoint, north_m: -187.282, east_m: 170.332, alt_m: 45}
  - {type: waypoint, north_m: -192.031, east_m: 106.307, alt_m: 45}
  - {type: waypoint, north_m: 115.899, east_m: 100.864, alt_m: 30}
  - {type: waypoint, north_m: 114.819, east_m: 26.809, alt_m: 30}
  - {type: waypoint, north_m: -21.460, east_m: 32.605, alt_m: 30}

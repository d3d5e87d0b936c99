# The paper's square: four 10 m sides flown at 10 m above home, starting and ending over home.
# Local frame (north_m, east_m, alt_m = height above home): it is anchored at the vehicle's home on upload.
version: 1
name: paper-square
settings:
  bounding_box_m: 20.0       # longest leg (m), the paper's bounding box
  default_alt_m: 10.0        # height above home (m) for items that give none
  speed_mps: 3.0             # cruise speed (m/s), WPNAV_SPEED
  acceptance_radius_m: 0.635 # capture radius (m), the paper's propeller arm span
items:
  - {type: takeoff, alt_m: 10}
  - {type: waypoint, north_m: 10, east_m: 0, alt_m: 10}
  - {type: waypoint, north_m: 10, east_m: 10, alt_m: 10}
  - {type: waypoint, north_m: 0, east_m: 10, alt_m: 10}
  - {type: waypoint, north_m: 0, east_m: 0, alt_m: 10}

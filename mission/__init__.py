"""Missions as data: formats, validation, geodesy, leg planning and MAVLink mission transfer."""

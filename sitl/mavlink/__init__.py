"""The vehicle's MAVLink 2 endpoint: transports, links, telemetry and the mission protocol."""

"""The companion computer: the Kalman estimator and position controller flying the vehicle
in OFFBOARD over MAVLink (SET_ATTITUDE_TARGET), as a MAVSDK offboard script drives PX4.

- ``link``: the MAVLink connection (injectable transport), heartbeat, streams, commands, modes
- ``telemetry``: the vehicle's messages decoded into measurement and state types
- ``loop``: the estimator + controller step clocked by the vehicle's timestamps, with timing
- ``jobs``: what to fly (hover, helix, bow-tie, waypoints, the vehicle's mission)
- ``supervisor``: health checks, failsafes, signals, reconnection: one flight end to end
- ``records``: the flight's .tlog and CSV log
- ``report``: metrics and figures from a CSV log
- ``daemon``: unattended operation from a TOML configuration, JSON-lines logs
"""

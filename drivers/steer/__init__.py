"""Steer driver: `steer/cmd` to an AgOpenGPS steering module over serial (PGN 254), its status back.

`protocol` is the wire codec (no I/O; the simulator's vehicle uses it too), `watchdog` the pure
send/stop logic, `link` the loop over a serial port, `node` the shell. See README.md.
"""

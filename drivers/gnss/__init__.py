"""GNSS driver: NMEA 0183 from a serial port or a log file, one `gnss/fix` per receiver epoch.

`nmea` decodes (no bus), `port` is the reconnecting serial port, `source` turns bytes into fixes,
`node` is the shell, `cli` is `rowpilot gnss parse`. See README.md.
"""

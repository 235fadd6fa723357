"""sim_gnss: the simulated RTK receiver, NMEA into a pty for the real gnss driver."""

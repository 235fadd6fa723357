"""Many rovers on one network: the swarm router and the base station.

- `rowpilot.swarm.router`: `rowpilot router`, a Zenoh session in router mode that links the rovers'
  graphs and the base station (TLS + user/password + access control per rover namespace).
- `rowpilot.swarm.base`: `rowpilot base`, discovers rovers by liveliness (`rover/<id>/alive`, the
  launcher's token) and shows their state, fix quality, speed and cross-track error, and their tracks.

The simulated swarm (each rover in its own rows) and `rowpilot eval swarm` are evaluations:
`rowpilot.evals.scenes.swarm` and `rowpilot.evals.swarm`.
"""

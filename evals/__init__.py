"""Evaluations, installed as rowpilot.evals: each module scores a part or the whole launched graph and
prints its figures, last line `summary: ...` (`rowpilot eval NAME`, see rowpilot/cli.py).

- one module per evaluation: `rows`, `bolls`, `edge`, `headland`, `approach` (a node's algorithm in-process
  on simulated frames), `guidance` and `turn` (the in-process closed loop: receiver, fuser, pilot,
  vehicle), `swarm`, `mission`, `chaos` (launched graphs), `session`, `headland_session` (a
  recording scored against the simulator's truth), `track` (a real RTK track through the fuser);
- `common`: what several of them share (the loop's rates, the modelled rows vision, the receiver of
  a run, the rigs and presets);
- `scenes/`: synthetic scenes without the simulator's renderer, for evaluations, tests and bench/.

New evaluations go here, not inside a node package: a node never imports an evaluation, and bench/
may import from here but never the reverse.
"""

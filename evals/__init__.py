"""Evaluations, installed as rowpilot.evals: each module scores a part or the whole launched graph and
prints its figures, last line `summary: ...` (`rowpilot eval NAME`, see rowpilot/cli.py).

New evaluations go here, not inside a node package: a node never imports an evaluation, and bench/
may import from here but never the reverse. (The older per-node evaluations still live in
nodes/*/evaluate.py; issue 22 moves them.)
"""

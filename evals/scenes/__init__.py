"""Synthetic scenes of the evaluations, tests and benchmarks, without the simulator's renderer:
`bolls` (the closed-form textured field with white discs), `bolls_camera` (a camera source node
drifting over it, for a bolls graph), `edge` (closed-form crop-edge step scenes: cloud and depth),
`swarm` (the graphs of n simulated rovers on one field)."""

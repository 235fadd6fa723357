"""Headland node: end-of-row detection, its 3-D position and seed 002's arc turn path (main in node.py)."""

"""live: the running graph in Foxglove over its WebSocket protocol (see node.py and README.md)."""

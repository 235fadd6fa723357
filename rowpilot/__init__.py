"""rowpilot: perception and guidance for small rovers in row crops, as a dataflow graph over Zenoh."""

__version__ = "0.1.0"

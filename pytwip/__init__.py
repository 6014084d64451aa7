"""pytwip: Python bindings, SIL runner and CLI for the twip firmware."""
__version__ = "0.1.0"

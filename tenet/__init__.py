"""TeNet: a frozen text encoder and a hypernetwork turn a sentence into a compact MLP policy."""

__version__ = "0.1.0"

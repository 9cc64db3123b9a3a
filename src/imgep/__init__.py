"""imgep: intrinsically motivated goal exploration with engineered and learned goal spaces."""

__version__ = "0.1.0"

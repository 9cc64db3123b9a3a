"""imgep: intrinsically motivated goal exploration with engineered and learned goal spaces."""

from imgep.numerics import pin_from_environment

__version__ = "0.1.0"

pin_from_environment()  # before anything imports torch: torch, oneDNN and MKL read their kernel settings once

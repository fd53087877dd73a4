"""vfi: hybrid vision-force connector insertion."""

__version__ = "0.1.0"

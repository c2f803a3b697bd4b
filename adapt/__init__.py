"""adapt: in-context adaptation of self-supervised ViTs for visual place recognition."""

__version__ = "0.1.0"

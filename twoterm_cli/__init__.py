"""twoterm: runtime safety filtering around two-terminal hazards."""

__version__ = "0.1.0"

"""The package version, on the ground floor so that any layer may record it without
importing the package's top level (which imports every layer)."""

__version__ = "0.1.0"

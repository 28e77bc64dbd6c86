"""NeoFlight: an assistive drone flight stack implementing NeoARCADE distance estimation."""

__version__ = "0.1.0"

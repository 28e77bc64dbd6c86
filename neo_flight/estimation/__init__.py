"""neo_flight/estimation."""

"""neo_flight/perception."""

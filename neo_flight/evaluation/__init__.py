"""neo_flight/evaluation."""

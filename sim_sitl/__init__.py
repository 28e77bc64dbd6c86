"""sim_sitl."""

"""The console script's stable entry point (`neo_flight.cli:main`); the CLI lives in neo_flight.app.cli."""
from neo_flight.app.cli import build_parser, main

__all__ = ["build_parser", "main"]

if __name__ == "__main__":  # `python -m neo_flight.cli`, as the tests and docs run it
    raise SystemExit(main())

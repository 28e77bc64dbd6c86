"""Validation campaigns (`neo-flight campaign`): scenarios × seeds × profiles, each run a lockstep simulated
flight in its own folder, on a local process pool or a Ray cluster, resumable, with one report.

`spec` (the YAML spec and its checks), `run` (the output folder, resume), `executor` (one run on a worker),
`local_pool` / `ray_backend` (where runs fly), `stats` / `report` / `figures` / `compare` (the results).
"""

"""Randomised direction-fault sweeps: draw cases, run each headless, score, report.

A case (cases.SweepCase, a frozen record, so it pickles to worker processes and cluster
workers and prints in a report) is a run of the paper's reference with friction,
optionally plant mass errors and a tool force, then two direction events
(config/sweep.yaml says what is drawn). Per event it scores recovery (every |e| inside
the band for the hold time; the band is 1 deg, or the case's own fault-free run's worst
error plus a margin when a large force keeps even that out of 1 deg), peak |e|, the
longest saturation, and false switches (sign changes on joints whose actuator was never
reversed).

Cases are drawn up front from one seed and every run is deterministic, so a sweep
gives the same results with any number of processes, or on a cluster.

One concern a module: `config` (config/sweep.yaml read and checked), `robots` (the
models every run of a worker shares), `cases` (drawing a case, and a case as a scenario),
`scoring` (one case run and scored, a law's summary), `engines` (every case with every
law, in this process, a process pool or on a Dask cluster), `outputs` (sweep.json,
cases.csv, report.md and the figures) and `command` (`dualarm sweep` from its arguments
to its files). `dualarm sweep` (sweep_cli.py) and bench/bench_direction_sweep.py call
them; they depend on the plant, the laws and the metrics only.
"""

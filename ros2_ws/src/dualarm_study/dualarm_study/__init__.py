"""dualarm studies: the headless closed loop, the study over the graph, sweeps and the CLI."""

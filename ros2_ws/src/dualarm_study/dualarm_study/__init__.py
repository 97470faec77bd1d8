"""dualarm studies: the headless closed loop, the study over the graph, sweeps, analysis
and the `dualarm` command line."""

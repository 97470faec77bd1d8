"""dualarm shared utilities: configuration, topic contract, node mains, bags and analysis."""

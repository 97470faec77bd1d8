"""dualarm shared utilities: configuration, topic contract, node mains and bags."""

"""dualarm shared utilities: configuration, middleware runtime, bags and analysis."""

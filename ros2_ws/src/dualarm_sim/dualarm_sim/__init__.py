"""dualarm simulator: the Pinocchio multi-arm plant, scenario timeline and their nodes."""

"""dualarm controller: synchronous sliding-mode control laws and the controller node."""

"""The robot as the simulator and the controller both know it.

The dual-arm description (URDFs and their placement, from the description tree) and
its Pinocchio model, the drives' datasheet (the description's `sensors` block), and the
reference trajectory the arms are to follow. The share folder holds the URDFs and the
configuration files. Pure: no middleware.
"""

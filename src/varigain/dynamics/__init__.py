"""Compiled rigid-body algorithms: kinematics, dynamics and the small solvers the loop needs."""

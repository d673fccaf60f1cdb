"""Peer implementations of the same switched ISM loop: a straightforward Pinocchio loop and a
MuJoCo loop. They read the same scenario and the same URDF as ism_robot and draw the same noise."""

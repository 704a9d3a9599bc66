"""Vehicle models: the 3-DOF coordinated-turn UAV and the 6-DOF fixed-wing plant."""

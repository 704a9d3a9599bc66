"""Controllers: the interface, the mode registry, L1, the MPC and its helpers."""

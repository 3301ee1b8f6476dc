"""The soak: the closed loop under a seeded schedule of faults, checked from the true plant."""

"""Emulated hardware: Creates on pseudo-terminals, their world, the synthetic camera, the bed."""

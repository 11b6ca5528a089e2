"""Simulation: the closed loop (one stepper), the episode runner, the trace, the Gymnasium env, the frames."""

"""Analysis: metrics of a trace, the linearised closed loop, validation of plant and controller."""

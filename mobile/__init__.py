"""The service robot's base: a simulated office and arena, laser and omni camera, Ch. 6 and 8."""

"""The flight-control core: guidance, reference, observers, attitude laws, velocity loop,
allocation and the tick that composes them. Pure: no I/O, no clock, no randomness."""

"""The closed loop: the compiled loop, its Python face, one sample at a time, other plants."""

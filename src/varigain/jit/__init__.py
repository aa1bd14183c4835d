"""The code generator: kernels traced on symbols, emitted as Python, compiled and cached."""

"""CasADi helpers shared by every layer: fast numeric calls, compiling to C, symbolic
factorizations."""

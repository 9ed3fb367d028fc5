"""The shared vocabulary of the toolkit: its exceptions and its input validation."""

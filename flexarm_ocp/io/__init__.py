"""File I/O shared by every layer: atomic writes and the trajectory CSV layout."""

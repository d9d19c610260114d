"""Tasks defined in the tests: the proof that a task is one file plus a registration."""

"""Pure control maths: numbers and ``dt`` in, numbers out. No clock, no I/O, no config files."""

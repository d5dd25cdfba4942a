"""The Drake pick station: the composition root (diagram builder, detector system, command line)."""

"""Thin pythonfmu wrappers that map FMI variables onto the model classes."""

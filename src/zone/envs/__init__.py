"""Worlds the students and teachers act in."""

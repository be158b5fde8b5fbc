"""Foundations every room of the core uses: errors, parameters, termination, progress."""

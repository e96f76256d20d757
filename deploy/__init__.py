"""Composition: scenario loading, the runs (in-process, later distributed), the CLI.

The only package that composes processes and nodes of the other packages.
"""

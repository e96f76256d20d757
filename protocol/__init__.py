"""The wire contract: key expressions, message types, codec and the Bus.

This package imports no other package of the project (tests/test_architecture.py
checks it): everything agents and the world exchange is defined here.
"""

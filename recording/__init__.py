"""Observers: the truth log, the measures of design.md section 7, (later) MCAP recording."""

"""One robot: the paper's dynamics (eqs. 1-18), the formation catalogue, the agent node.

Imports ``protocol`` only, never ``world``: an agent knows only what arrives
on its own keys.
"""

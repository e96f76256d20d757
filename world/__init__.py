"""The world: arena and obstacles, unicycle kinematics, collisions, IR ray casting.

Imports ``protocol`` only, never ``agents``.
"""

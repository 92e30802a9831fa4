"""The synthetic indoor world: scenes, a vectorised ray caster and simulated sensors.

Everything here is simulation, clearly named as such (``SimulatedTeacher`` is not a real
teacher). Every output is a pure function of the config and the seed.
"""

"""Results of the foot model: plantar pressure, kinematic measures, pictures, the HTML report.

Modules: :mod:`~biofoot.post.pressure` (insole-top pressure from the insole's nodal forces),
:mod:`~biofoot.post.measures` (navicular drop, arch height, subtalar slip, first metatarsal
head), :mod:`~biofoot.post.figures` (PNGs), :mod:`~biofoot.post.report` (``report.html``).
"""

"""The foot FE model: multi-region tet mesh, foot frame, springs, load cases.

Modules: :mod:`~biofoot.model.surfaces` (reading and preparing bone/skin surfaces),
:mod:`~biofoot.model.frame` (foot frame, insole plane, leg axis), :mod:`~biofoot.model.insole`
(clipping the sole and building the insole slab), :mod:`~biofoot.model.mesh` (TetGen
multi-region mesh), :mod:`~biofoot.model.quality` (mesh quality report),
:mod:`~biofoot.model.springs` (tendons and ligaments), :mod:`~biofoot.model.case`
(the FE case for :mod:`biofoot.fem`). Units: mm, N, MPa.
"""

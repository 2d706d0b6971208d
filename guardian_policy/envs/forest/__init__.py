"""ForestTarget: quadrotor flight through a seeded forest to a red chair, on RotorPy.

One file per part: :mod:`.world` (seeded forest, seasons, collision tests), :mod:`.mesh`
(its triangle meshes), :mod:`.camera` (the ray-cast RGB camera), :mod:`.drone` (RotorPy
multirotor and the velocity flight controller), :mod:`.forest_target` (the gymnasium
env), :mod:`.render` (``rgb_array`` frames), :mod:`.expert` (privileged scripted pilot)
and :mod:`.evaluate_expert` (its evaluation CLI). Submodules import RotorPy / trimesh /
Embree, so this file imports nothing eagerly.
"""

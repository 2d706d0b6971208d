"""CanyonRun: fixed-wing canyon flight on JSBSim with ray-cast observations.

One file per part: :mod:`.world` (seeded canyon, obstacles, waypoints), :mod:`.mesh`
(its triangle meshes), :mod:`.frames` (body/world rotations), :mod:`.aircraft` (JSBSim and control laws), :mod:`.raycast`
(the observation image), :mod:`.canyon_run` (the gymnasium env), :mod:`.render`
(``rgb_array`` frames), :mod:`.expert` (privileged scripted pilot) and
:mod:`.evaluate_expert` (its evaluation CLI). Submodules import JSBSim / trimesh, so this
file imports nothing eagerly.
"""

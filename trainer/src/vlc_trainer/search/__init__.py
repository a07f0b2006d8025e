"""Searching against a reward in the simulator: what an optimizer makes of the critic.

options.py   how a search runs: the options vlc-bench optimize and vlc-harden share (torch-free)
plans.py     open-loop plans (held actions) and the searches over them (CMA-ES, random)
rollouts.py  plans played in Meta-World, rendered as the actors render, scored by a vlc-server
search.py    one (task, scene) searched against every objective: optima, exploit, mined plans
"""

# What a search can maximise (search.py's table); here, torch-free, for the options that name them.
OBJECTIVES = ("critic", "critic+sparse", "dense", "random", "sparse")

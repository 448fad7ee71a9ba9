"""The ``swarm`` command line: the composition root that wires the three packages together.

Only this package imports ``swarm_agent``, ``controller_host`` and ``sim_bridge`` side by side;
the packages themselves keep the dependency direction of DESIGN.md.
"""

__all__: list[str] = []

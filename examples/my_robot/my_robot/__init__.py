"""my_robot: a hitab-swarm plugin package (domain ``my_robot``, driver ``point_robot``).

* :mod:`my_robot.domain` -- what the robots can do and sense: behaviors ``Stop`` and
  ``GoTo(target)``, features ``DistanceTo(target)`` and ``Sees(target)``, targets ``Beacon``
  and ``Home``;
* :mod:`my_robot.driver` -- point robots on a plane, simulated inside the agent process, that
  see one beacon;
* :mod:`my_robot.lesson` -- teaches ``Approach`` (go to the beacon, stop near it) through the
  training API, as a person at the console would;
* ``fleet.toml`` -- a fleet of two such robots under one controller.
"""

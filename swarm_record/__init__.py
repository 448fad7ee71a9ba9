"""Recording and replaying fleets (MCAP), and demonstrations kept as episodes.

A client of the wire contract like any other (it imports ``swarm_agent.wire`` and nothing of
the host): ``recorder`` writes a fleet's traffic to MCAP, ``replay`` republishes it,
``mcap_io`` reads and writes the files, ``schemas`` holds a JSON Schema per message type.
"""

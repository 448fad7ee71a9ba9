"""The trainer's web console: a Zenoh client of a fleet serving one page and a JSON API.

:mod:`.model` keeps the fleet's picture from the wire, :mod:`.link` feeds it and reaches the
host's training service, :mod:`.server` serves the page (``static/``), the API and the live
WebSocket. Start it with ``swarm console`` (swarm_cli/console.py); the API is in
docs/console.md.
"""

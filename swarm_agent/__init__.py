"""swarm_agent package."""

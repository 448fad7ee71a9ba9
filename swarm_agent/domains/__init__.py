"""Domains: registries of atomic behaviors, features and targets for one kind of robot world."""

"""Scripted demonstrators: programs that play the trainer through the training API."""

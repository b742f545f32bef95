"""Learned models: the VIN planner (and, as they land, the memory module and MAGAT)."""

"""Trainers, one per model, and the loop pieces they share."""

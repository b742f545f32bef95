"""Trainers, one per model (each module's ``command`` is its ``d2m2n train`` command), and the
loop pieces they share (:mod:`d2m2n.train.common`)."""

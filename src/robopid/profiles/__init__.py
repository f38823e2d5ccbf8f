"""Profiles: the defaults of one kind of study that the generic layers must not know."""

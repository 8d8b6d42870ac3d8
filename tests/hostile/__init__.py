"""Hostile input and careless users: files, paths, stages and a seeded fuzz of the formats."""

"""Rendering: Mitsuba variant choice, the plugins, fabric geometry, the appearance models, scenes and renders
(Mitsuba imported lazily; importing the package imports nothing else, so the command line starts fast).

Never imports the catalogue: render jobs must run on remote workers.
"""

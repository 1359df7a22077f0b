"""This folder, installed as the package data ``flexobs.data.experiments`` (see pyproject.toml).

The marker lets an editable install map the folder as a package too; nothing imports code here.
"""

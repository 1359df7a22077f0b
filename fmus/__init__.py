"""This folder, installed as the package data ``flexobs.data.fmus`` (see pyproject.toml).

The marker lets an editable install map the folder as a package too; nothing imports code here.
"""

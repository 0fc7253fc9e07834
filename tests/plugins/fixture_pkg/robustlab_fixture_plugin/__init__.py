"""A robustlab plug-in fixture: ``obs_gain`` (a miscalibrated sensor) and ``constant`` (an agent
that always pushes the same way). Importing it imports nothing until an entry is looked up."""

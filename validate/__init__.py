"""omnisynth.validate: what can be recovered from a dataset folder, compared with its truth.

Reads only the dataset folder (dataset.json, images): it needs neither the spec nor Mitsuba.
"""

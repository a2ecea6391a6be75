"""omnisynth.validate: what can be recovered from a dataset folder, compared with its truth.

Reads only the dataset folder (dataset.json, images): it needs neither the spec nor Mitsuba.
"""

if __name__ != "omnisynth.validate":  # the folder is installed as omnisynth.validate only
    raise ImportError(f"import omnisynth.validate, not {__name__!r} (pip install -e . first)")

"""Planning-frame features and the k-means motion-primitive library (stage: build-primitives, DESIGN §5).

Modules: ``features`` (the one world → normalised planning-frame transform, nearest labels),
``library`` (k-means and the canonical order), ``io`` (schema ``e2eplan/primitives``,
``read_primitives``), ``stage`` (``main``), ``plot`` (``save_library_png``).
"""

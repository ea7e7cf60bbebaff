"""``pstrack annotate``: a local click-annotation page (issue 19).

- :mod:`pstrack.annotate.store`: the labels of one sequence being annotated (clicks,
  points pre-placed from motion, points filled between keyframes, not-visible marks,
  flags), written atomically on every change;
- :mod:`pstrack.annotate.preview`: the live TFP pseudo boxes of one frame;
- :mod:`pstrack.annotate.app`: the FastAPI app serving the page (``static/``) and its API.

The store and the preview need only pstrack's own dependencies; the app needs the
``annotate`` extra (``pip install 'pstrack[annotate]'``).
"""

"""Labelling tools' formats: clicks in (``pstrack import``), boxes and tracks out
(``pstrack export``).

In: ``cvat-video`` (CVAT for video 1.1 XML or its export zip, :mod:`.cvat`),
``label-studio`` (JSON export of keypoint tasks, :mod:`.label_studio`), ``csv``
(``frame,id,x,y`` with a header, :mod:`.csv_points`).
Out: ``cvat-video``, ``label-studio`` (``videorectangle`` tasks), ``coco`` (with video
fields, :mod:`.coco`), ``yolo`` (:mod:`.yolo`), ``mot`` (MOTChallenge gt layout, :mod:`.mot`).
Everything inside is pixels and 1-based MOT frames; each module converts at its edge.
:func:`.importing.import_points` and :func:`.exporting.export_boxes` are what the two
commands call.
"""

IMPORT_FORMATS = ("cvat-video", "label-studio", "csv")
EXPORT_FORMATS = ("cvat-video", "label-studio", "coco", "yolo", "mot")

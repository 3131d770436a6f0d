"""The end-to-end demo (``viseme-studio demo``): the whole pipeline on a new face, a report
with pictures and a project to open. Above ``export`` in the layer order (it calls every stage,
the renderer and the exporters), below ``views`` and ``cli``."""

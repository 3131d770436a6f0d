"""Batches at studio scale on dask.distributed: thousands of dialogue lines, archives of takes.

The work of one item is the single command's own function (``animate_item`` in
:mod:`app.cli.animate`, ``track_item`` in :mod:`app.cli.track`), handed to
:func:`app.batch.runner.run_batch` by :mod:`app.cli.batch`, so a batch output is the same bytes
as the same item run alone. This package knows nothing of speech or tracking:

* :mod:`app.batch.manifest` reads the manifest of a batch (CSV or JSON lines);
* :mod:`app.batch.ledger` keeps the done-manifest (input hash, output hash, time per item), the
  failures file, the lock of the output folder and the hashes;
* :mod:`app.batch.runner` runs the items on a dask.distributed cluster (an embedded
  ``LocalCluster`` or ``--scheduler ADDRESS``) with a progress bar.

It sits above ``app.export`` (its items export) and below the command line.
"""

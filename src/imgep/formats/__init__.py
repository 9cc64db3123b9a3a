"""The on-disk formats, one module each: it writes, reads, validates and versions its files.

- ``run``: a run folder (``history.npz`` + ``run.json``);
- ``manifest``: a campaign's ``campaign.json``;
- ``dataset``: an image dataset (``.npz``);
- ``model``: a trained VAE (``.npz``);
- ``robotlog``: a robot log (one folder per robot run, appended episode by episode, torn tails recovered), with
  ``robotrecords`` (a history row <-> an episode record) and ``robotarchive`` (the compacted logs of ``robot_logs/``).
"""

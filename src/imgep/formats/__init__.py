"""The on-disk formats, one module each: it writes, reads, validates and versions its files.

- ``run``: a run folder (``history.npz`` + ``run.json``);
- ``manifest``: a campaign's ``campaign.json``;
- ``dataset``: an image dataset (``.npz``);
- ``model``: a trained VAE (``.npz``).

The robot log (one folder per robot run, appended episode by episode) is the robot experiment's format and
joins them as its own module.
"""

"""File formats and the project document: load, validate, migrate, atomic save; importers and
exporters."""

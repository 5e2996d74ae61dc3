"""Data: the dataset format and the importers of outside records."""

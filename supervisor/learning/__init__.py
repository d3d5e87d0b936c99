"""Training, tuning, export and evaluation of supervisory policies (the only torch/SB3 importer)."""

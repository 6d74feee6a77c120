"""GTSAM factor definitions and noise models for egograph's object map."""

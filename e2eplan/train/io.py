"""The model artifact (schema ``e2eplan/model``): re-exported from :mod:`e2eplan.model.io`, where its
one reader and writer live beside the model (this module stays so that existing imports work)."""

from e2eplan.model.io import MODEL_SCHEMA, MODES, ROOT_ATTRS, WEIGHTS, ModelFile, read_model_file

__all__ = ["MODEL_SCHEMA", "MODES", "ROOT_ATTRS", "WEIGHTS", "ModelFile", "read_model_file"]

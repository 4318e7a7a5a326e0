"""Network ↔ model file: re-exported from :mod:`e2eplan.model.io`, where the one writer
(:func:`write_model`) and the one reader (:func:`load_network`, :func:`load_trained`) live beside
the model (this module stays so that existing imports work)."""

from e2eplan.model.io import (check_settings, expected_shapes, load_network, load_trained, network_from_arrays,
                              state_arrays, trained_common, write_model)

__all__ = ["check_settings", "expected_shapes", "load_network", "load_trained", "network_from_arrays", "state_arrays",
           "trained_common", "write_model"]

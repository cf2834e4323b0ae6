"""The trained active model and its file format (``.npz``, no pickles)."""

from glaam.activemodel.model import ActiveModel, default_model_path, load_active_model, models_dir
from glaam.activemodel.protocol import PerturbationProtocol

__all__ = ["ActiveModel", "PerturbationProtocol", "default_model_path", "load_active_model", "models_dir"]

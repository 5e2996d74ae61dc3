"""The UDE: learned cable-tension networks embedded in the slung-load dynamics and
trained through the solver (see `docs/ude.md`)."""

from .checkpoint import CheckpointError as CheckpointError
from .config import TrainConfig as TrainConfig
from .config import config_from_dict as config_from_dict
from .config import load_config as load_config
from .config import load_run_config as load_run_config
from .data import Samples as Samples
from .data import Windows as Windows
from .data import make_samples as make_samples
from .data import make_windows as make_windows
from .evaluation import compare_with_baselines as compare_with_baselines
from .evaluation import converged_beads as converged_beads
from .evaluation import evaluate_model as evaluate_model
from .features import Normalisation as Normalisation
from .features import cable_features as cable_features
from .features import relative_motion as relative_motion
from .losses import ChannelScales as ChannelScales
from .losses import LossStatic as LossStatic
from .losses import fit_channel_scales as fit_channel_scales
from .losses import predict_forces as predict_forces
from .losses import tension_loss as tension_loss
from .losses import trajectory_loss as trajectory_loss
from .losses import trajectory_loss_terms as trajectory_loss_terms
from .models import ModelSpec as ModelSpec
from .models import TensionNetwork as TensionNetwork
from .models import apply_mlp as apply_mlp
from .models import num_parameters as num_parameters
from .models import split as split
from .models import trainable_filter as trainable_filter
from .models import with_dense as with_dense
from .models import zero_correction as zero_correction
from .problem import UDEProblem as UDEProblem
from .problem import adjoint_options as adjoint_options
from .problem import paper_ude_problem as paper_ude_problem
from .problem import state_error as state_error
from .problem import state_error_loss as state_error_loss
from .problem import train_direct as train_direct
from .problem import ude_loss as ude_loss
from .serialization import ModelFileError as ModelFileError
from .serialization import load_model as load_model
from .serialization import save_model as save_model
from .training import Trainer as Trainer
from .training import TrainingError as TrainingError
from .training import TrainResult as TrainResult
from .training import build_model as build_model
from .training import resolve_beads as resolve_beads
from .training import train as train

__all__ = ["ChannelScales", "CheckpointError", "LossStatic", "ModelFileError", "ModelSpec", "Normalisation",
           "Samples", "TensionNetwork", "TrainConfig", "TrainResult", "Trainer", "TrainingError",
           "UDEProblem", "Windows", "adjoint_options", "apply_mlp", "build_model", "cable_features",
           "compare_with_baselines", "config_from_dict", "converged_beads", "evaluate_model",
           "fit_channel_scales", "load_config", "load_model", "load_run_config", "make_samples",
           "make_windows", "num_parameters", "paper_ude_problem", "predict_forces", "relative_motion",
           "resolve_beads", "save_model", "split", "state_error", "state_error_loss", "tension_loss", "train",
           "train_direct", "trainable_filter", "trajectory_loss", "trajectory_loss_terms", "ude_loss",
           "with_dense", "zero_correction"]

"""The route's adapted model (``model/model.pt`` + ``model/config.yaml``), its checkpoint hash,
and the off-the-shelf model it started from."""

from __future__ import annotations

from adapt.build import build_model
from adapt.config import Config, load_config
from adapt.errors import DataError
from adapt.models.vpr import VPRModel
from adapt.routes.store import RouteStore, sha1_file
from adapt.runs import seed_everything
from adapt.utils.io import first_line, load_torch_file


def off_the_shelf(cfg: Config) -> VPRModel:
    """The model ``fit`` starts from: same seed, so the same initial head."""
    seed_everything(cfg.seed)
    return build_model(cfg)[0].eval()


def load_adapted(store: RouteStore) -> tuple[Config, VPRModel, str]:
    """(config, adapted model, sha1 of model.pt)."""
    path = store.model_file()
    cfg = load_config(store.model_dir / "config.yaml")
    sha = sha1_file(path)
    model = off_the_shelf(cfg)
    state = load_torch_file(path, "route model")
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError, ValueError) as e:
        raise DataError(f"cannot load {path} into the model of {path.parent / 'config.yaml'}: {first_line(e)}") from None
    return cfg, model.eval(), sha

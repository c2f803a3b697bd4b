"""The route's adapted model (``model/model.pt`` + ``model/config.yaml``), its checkpoint hash,
and the off-the-shelf model it started from."""

from __future__ import annotations

from adapt.build import build_model
from adapt.config import Config, load_config
from adapt.models.adapted import AdaptedModel
from adapt.models.vpr import VPRModel
from adapt.routes.store import RouteStore
from adapt.runs import seed_everything


def off_the_shelf(cfg: Config) -> VPRModel:
    """The model ``fit`` starts from: same seed, so the same initial head."""
    seed_everything(cfg.seed)
    return build_model(cfg)[0].eval()


def load_adapted(store: RouteStore, device: str = "cpu") -> tuple[Config, AdaptedModel, str]:
    """(config, adapted model, sha1 of model.pt): the model is rebuilt from model.pt alone,
    never from the backbone checkpoint it started from."""
    from adapt.loading import load

    path = store.model_file()
    cfg = load_config(store.model_dir / "config.yaml")
    model = load(path, device=device)
    return cfg, model, model.checkpoint_sha1

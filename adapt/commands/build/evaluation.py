"""How descriptors are extracted and searched (``eval.*``), and the monitors that evaluate
while training."""

from __future__ import annotations

from adapt.commands.build.data import build_val_world
from adapt.commands.build.model import check_patch_multiple, eval_precision
from adapt.config import Config
from adapt.errors import ConfigError
from adapt.evaluation.evaluate import SearchOptions, SequenceOptions
from adapt.evaluation.extract import ExtractOptions
from adapt.evaluation.sequence import SequenceSettings
from adapt.evaluation.target import EvalTarget
from adapt.models.backbone import ViTBackbone
from adapt.models.heads import HEADS
from adapt.training.monitor import NetworkMonitor, RecallMonitor, monitor_heads
from adapt.utils.device import resolve_device
from adapt.utils.paths import cache_dir


def extract_options(cfg: Config, device=None, size: tuple[int, int] | None = None, *, monitor: bool = False) -> ExtractOptions:
    """How ``eval.*`` extracts descriptors: at ``size`` (default ``data.image_size``) on
    ``device`` (default ``runtime.device``). A monitor's (``monitor``) has no descriptor cache
    and no torch.compile, since its weights change every time, and fails on a bad image."""
    e = cfg.eval
    common = dict(
        size=cfg.data.image_size if size is None else size,
        batch_size=e.batch_size,
        device=resolve_device(cfg.runtime.device) if device is None else device,
        precision=eval_precision(cfg),
        num_workers=e.num_workers,
        crop_ratio=cfg.data.crop_ratio,
    )
    if monitor:
        return ExtractOptions(**common)
    return ExtractOptions(
        **common,
        skip_bad=cfg.data.on_bad_image == "skip",
        cache_dir=cache_dir(cfg.cache.descriptors_dir, "descriptors"),
        compile=e.compile,
    )


def sequence_options(cfg: Config) -> SequenceOptions:
    """How ``eval.sequence`` matches along the route, beside single-frame search."""
    q = cfg.eval.sequence
    settings = SequenceSettings(
        length=q.length,
        v_min=q.v_min,
        v_max=q.v_max,
        velocities=q.velocities,
        reverse=q.reverse,
        contrast=q.contrast,
        contrast_window=q.contrast_window,
        scores=q.scores,
        temperature=q.temperature,
        relocalise=q.relocalise,
        agreement=q.agreement,
    )
    return SequenceOptions(q.method, settings)


def search_options(cfg: Config) -> SearchOptions:
    """How ``eval.*`` searches the map: the recall Ks, the saved top K and the index."""
    e = cfg.eval
    return SearchOptions(
        ks=e.recall_ks,
        save_top_k=e.save_top_k,
        index=e.index,
        index_kwargs={"ivf_lists": e.ivf_lists, "ivf_probe": e.ivf_probe, "pq_m": e.pq_m},
    )


def build_monitor(cfg: Config, backbone: ViTBackbone, device):
    """The teacher monitor of ``adapt pretrain``: R@1 and R@5 of ``backbone`` with each of
    ``pretrain.monitor_heads`` on the validation world, extracted as ``eval.*`` says at
    ``pretrain.monitor_size``, without a descriptor cache (the weights change every time)."""
    p = cfg.pretrain
    check_patch_multiple("pretrain.monitor_size", p.monitor_size, backbone, cfg.model)
    heads = {}
    for name in p.monitor_heads:
        if name not in monitor_heads():
            raise ConfigError(f"pretrain.monitor_heads: '{name}' is not a parameter-free head; valid: {', '.join(monitor_heads())}")
        heads[name] = HEADS[name](backbone.embed_dim, **HEADS[name].untrained_settings)
    route, database, queries = build_val_world(cfg)
    extract = extract_options(cfg, device, p.monitor_size, monitor=True)
    return RecallMonitor(backbone, heads, route, database, queries, extract, ks=(1, 5))


def build_fit_monitor(cfg: Config, network, modules, target: EvalTarget, device):
    """The ``eval.monitor_every`` monitor of a training run: R@1 and R@5 of ``network()`` on
    ``target``'s queries, extracted as ``eval.*`` says, without a descriptor cache."""
    extract = extract_options(cfg, device, monitor=True)
    return NetworkMonitor(network, modules, cfg.head.name, target.route, target.database, target.queries, extract, ks=(1, 5))

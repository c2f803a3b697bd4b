"""The configuration schema: frozen dataclasses, one per section, one comment per field.

Sections: ``data`` (the route and its splits), ``model`` (the backbone), ``head`` (the
aggregation head and one sub-section per head), ``train`` (what trains, how long, on which
batches), ``optim`` (AdamW and its schedules), ``dino`` (self-distillation: the DINO head,
temperatures, centring, the EMA teacher), ``infonce`` (the retrieval loss and its positives),
``crops`` (multi-crop), ``video`` (clips and DoRA's object tracking), ``lowlight`` (the
retrieval branch's low-light augmentation), ``cache`` (token and descriptor caches), ``eval``
(evaluation), ``runtime`` (device, precision, loader workers) and ``pretrain``. Each field's
``rule(default, *checks)`` states the range it must lie in (``adapt.utils.fields``);
``adapt.config.load`` reads YAML and overrides into it, and names the new place of a key
that has moved (``MOVED``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from adapt.utils.fields import (
    at_least,
    between,
    each,
    either,
    folder_name,
    nonempty,
    ordered,
    positive,
    rule,
    sums_to_one,
)

# sane ceilings: beyond them a typo (depth=1000, epochs=1e20) would only exhaust memory or time
MAX_DEPTH = 48
MAX_EPOCHS = 10**6
MAX_STEPS = 10**6
# every schedule is precomputed with one value per optimiser step
MAX_TOTAL_STEPS = 10**7
# pixels per side of a network input or crop: a ViT at 8192 px already holds 262144 patch
# tokens, so a larger side is a typo (2**31 px overflowed PIL's and torch's 32-bit sizes)
MAX_IMAGE_SIDE = 8192
# retrievals per query (Recall@K's K, the saved top K): the search holds K of them per query
# whatever the map's size (10 000 queries at K 10 000: 1.2 GB); VPR reports R@1 to R@100
MAX_RETRIEVED = 10_000


@dataclass(frozen=True)
class DataConfig:
    # which reader understands data.root: generic | gardens_point | vprbench | utm | robotcar
    format: str = "generic"
    # dataset folder; relative paths resolve from the working directory
    root: str = "data/synth"
    # traversal that serves as the map (database)
    database: str = rule("day", folder_name())
    # traversals localised against the database (comma-separated on the command line)
    queries: tuple[str, ...] = rule(("day_offset", "night"), nonempty(), each(folder_name()))
    # how traversals correspond: auto (radius when every traversal has positions, else index),
    # index (+-window frames), radius (within radius_m metres), gt (the dataset's ground truth)
    match: Literal["auto", "index", "radius", "gt"] = "auto"
    # +-k frames counted as the same place under index correspondence
    window: int = rule(3, at_least(0))
    # metres within which two frames show the same place under radius correspondence
    radius_m: float = rule(25.0, positive())
    # contiguous temporal blocks (train, val, test) per traversal, as fractions of its length
    # (of the distance travelled along it when it has positions; see adapt.data.splits)
    splits: tuple[float, float, float] = rule((0.6, 0.2, 0.2), each(at_least(0)), sums_to_one())
    # frames dropped before each block after the first so no positive pair straddles two
    # blocks; -1 means "data.window"
    guard: int = rule(-1, at_least(-1))
    # metres (traversals with positions only): a later block also drops every frame this close
    # to a frame of an earlier block of its traversal, and the val and test blocks drop every
    # frame this close to a train frame of any traversal of the route (of the same metric
    # frame: a route's odometry recordings each have their own), since adaptation trains on
    # every traversal's train block and a pass that starts earlier, or a loop, brings test
    # places near them; train blocks are never cut by it. -1 means data.radius_m, so no test
    # place lies within the match radius of a training frame
    guard_m: float = rule(-1.0, either(-1, at_least(0)))
    # network input size (height, width); frames are resized with their aspect ratio kept and
    # centre-cropped to it, never squashed (an image_size of the frames' own aspect ratio keeps
    # the whole view); each a multiple of the backbone's patch size (checked when it is built)
    image_size: tuple[int, int] = rule((224, 224), each(between(1, MAX_IMAGE_SIDE)))
    # in (0, 1]: frames are resized to just cover image_size / crop_ratio, then centre-cropped
    # to image_size; 1.0 crops only what the aspect ratio forces, 0.875 is the paper's resize
    # 256 + centre crop 224
    crop_ratio: float = rule(1.0, between(0, 1, lo_open=True))
    # what to do with an undecodable image: error (stop, naming it) or skip (drop and count)
    on_bad_image: Literal["error", "skip"] = "error"


@dataclass(frozen=True)
class ModelConfig:
    # timm architecture name (with or without a pretrained tag, e.g. vit_small_patch16_224.dino),
    # or an alias of adapt.models.aliases: dino_vits16, dinov2_vits14, dora_vits16
    backbone: str = "vit_small_patch16_224.dino"
    # auto (= timm): the timm tag's pretrained weights from the hub cache, downloaded when the
    # hub answers, missing ones an error naming the release; none: an explicit random init;
    # otherwise a local .pth/.pt/.safetensors file (DINO, DoRA, DINOv2 or timm layout)
    weights: str = "auto"
    # number of transformer blocks; 0 keeps the architecture's own (tests use 2-4)
    depth: int = rule(0, between(0, MAX_DEPTH))
    # stochastic depth of the student's ViT while it trains (DINO and DoRA train ViT-S with
    # 0.1); the EMA teacher and every evaluation run in eval mode, without it
    drop_path: float = rule(0.1, between(0, 1, hi_open=True))


def _head_config() -> type:
    """``head``: the name of the head, and one section per registered head holding its
    settings (``head.salad.clusters``), made of the dataclass each head file registers
    (``adapt.models.heads.registry``), so a new head brings its own section. Heads without
    settings (cls, mean) have none."""
    from adapt.models.heads import HEAD_ARGS, NoArgs

    fields = [("name", str, field(default="gem"))]
    fields += [(name, args, field(default_factory=args)) for name, args in sorted(HEAD_ARGS.items()) if args is not NoArgs]
    cls = dataclasses.make_dataclass("HeadConfig", fields, frozen=True)
    cls.__module__ = __name__
    cls.__doc__ = "head.name: the aggregation head, a name of adapt.models.heads.HEADS; head.<name>: its settings."
    return cls


HeadConfig = _head_config()


@dataclass(frozen=True)
class TrainConfig:
    # what trains: none | backbone (self-distillation) | head (InfoNCE, frozen backbone) |
    # two_stage (backbone, then head) | joint (both, l_ret * InfoNCE + l_dist * distillation)
    regime: Literal["none", "backbone", "head", "two_stage", "joint"] = "none"
    # self-distillation recipe, a name of adapt.training.distill.METHODS (one file each): dino
    # (multi-crop of single frames, Caron et al. 2021) | temporal_dino (multi-crop over a clip: the
    # teacher sees one frame, the student the others) | dora (Venkataramanan et al. 2024: objects
    # found in the teacher's last-layer attention on the clip's first frame are tracked through its
    # frames; the student sees each frame's global crop masked to each object, plus local crops of
    # that frame; one global crop box per clip)
    distill: str = "temporal_dino"
    # traversals trained on (their train blocks); empty means every traversal of the route
    traversals: tuple[str, ...] = rule((), each(folder_name()))
    # epochs of training (of the backbone stage in two_stage)
    epochs: int = rule(20, between(0, MAX_EPOCHS))
    # epochs of the head stage in two_stage
    head_epochs: int = rule(20, between(0, MAX_EPOCHS))
    # optimiser steps per epoch; 0 means one pass: an epoch is one pass of the distillation
    # pool (frames or clips) whenever distillation runs, the retrieval branch cycling through
    # its pair sampler alongside, else one pass of the pair sampler; so the backbone and joint
    # regimes run the same number of distillation steps
    steps_per_epoch: int = rule(0, between(0, MAX_STEPS))
    # anchor/positive pairs per step in the retrieval branch, all from one traversal
    batch_ret: int = rule(64, at_least(1))
    # frames (dino) or clips (temporal_dino, dora) per step in the distillation branch
    batch_dist: int = rule(16, at_least(1))
    # loss weights of L = l_ret * InfoNCE + l_dist * DINO
    l_ret: float = rule(1.0, at_least(0))
    l_dist: float = rule(1.0, at_least(0))
    # transformer blocks trained, counted from the last (with the final norm); -1 trains the
    # whole backbone, 0 none of it
    trainable_blocks: int = rule(-1, at_least(-1))
    # checkpoint every N optimiser steps (and always at the end of each epoch); 0: epochs only
    checkpoint_every: int = rule(0, at_least(0))
    # a continuation state file (student, EMA teacher, DINO centre: a route version's state.pt)
    # that the run starts from instead of the weights it builds; "" starts from those
    init_state: str = ""
    # traversals of train.traversals that are replayed: only replay_fraction of each one's
    # train block is trained on, as evenly spaced runs of frames (a continuation's earlier drives)
    replay: tuple[str, ...] = rule((), each(folder_name()))
    replay_fraction: float = rule(0.25, between(0, 1, lo_open=True))
    # a continuation's epochs (`adapt route adapt` from the active version) as a share of
    # train.epochs, at least one; the user's own train.epochs wins
    continue_fraction: float = rule(0.34, between(0, 1, lo_open=True))


@dataclass(frozen=True)
class OptimConfig:
    # learning rate per 256 samples: the peak is lr * lr_batch * world_size / 256
    lr: float = rule(5e-4, positive())
    # the batch that scales lr, one value for every stage and regime (the paper's
    # 5e-4 * bs / 256 with DINO's bs, the distillation batch), so the backbone-only and joint
    # regimes differ only in what they train, not in their step size
    lr_batch: int = rule(16, at_least(1))
    # linear learning-rate warm-up epochs
    warmup_epochs: int = rule(10, between(0, MAX_EPOCHS))
    # final learning rate of the cosine decay
    min_lr: float = rule(1e-6, at_least(0))
    # weight decay at the start and the end of its cosine schedule (none on biases and norms)
    weight_decay: float = rule(0.04, at_least(0))
    weight_decay_end: float = rule(0.4, at_least(0))
    # per-parameter gradient-norm clip (0 disables)
    clip_grad: float = rule(3.0, at_least(0))


@dataclass(frozen=True)
class DinoConfig:
    # DINO projection head to start distillation from: auto (the head of model.weights when
    # that checkpoint has one, as DINO/DoRA training checkpoints do, else a new one) |
    # checkpoint (the checkpoint's head; an error if it has none) | fresh (a new head)
    head_init: Literal["auto", "checkpoint", "fresh"] = "auto"
    # DINO head output prototypes, hidden and bottleneck widths; 0 follows the checkpoint's
    # head, or DINO's 65536 / 2048 / 256 for a new one (4096 prototypes is the CPU option, see
    # reports/bench/heads.md); a set width that differs from the checkpoint's is an error
    out_dim: int = rule(0, at_least(0))
    hidden: int = rule(0, at_least(0))
    bottleneck: int = rule(0, at_least(0))
    # weight-normalised last layer with magnitudes fixed at 1 (DINO ViT-S/16: true, DoRA
    # ViT-S: false); auto follows the checkpoint (its training args, else its head's
    # magnitudes) and is true without one
    norm_last_layer: Literal["auto", True, False] = "auto"
    # epochs during which the DINO head's last layer gets no gradient
    freeze_last_layer_epochs: int = rule(1, at_least(0))
    # temperatures: the teacher's warms up linearly over warmup_teacher_temp_epochs
    student_temp: float = rule(0.1, positive())
    teacher_temp: float = rule(0.04, positive())
    warmup_teacher_temp: float = rule(0.04, positive())
    warmup_teacher_temp_epochs: int = rule(0, between(0, MAX_EPOCHS))
    # teacher-centre EMA momentum
    center_momentum: float = rule(0.9, between(0, 1))
    # EMA teacher momentum, cosine from the first to the second value over training
    ema_momentum: float = rule(0.996, between(0, 1))
    ema_momentum_end: float = rule(1.0, between(0, 1))


@dataclass(frozen=True)
class InfoNCEConfig:
    # +-k frames of the same traversal that count as the anchor's positive
    pos_window: int = rule(3, at_least(1))
    # metres within which in-batch frames of an anchor's traversal are masked out of its
    # negatives where the traversal has positions (frames within +-pos_window ids always
    # are); -1 means data.radius_m, 0 masks by frame ids only
    mask_radius_m: float = rule(-1.0, either(-1, at_least(0)))
    # temperature, and whether to average both directions
    temp: float = rule(0.07, positive())
    symmetric: bool = False


@dataclass(frozen=True)
class CropsConfig:
    # multi-crop: global crops (teacher and student) and local crops (student only); the sizes
    # are multiples of the backbone's patch size (checked when a distilling student is built)
    n_global: int = rule(2, at_least(1))
    n_local: int = rule(8, at_least(0))
    global_size: int = rule(224, between(1, MAX_IMAGE_SIDE))
    local_size: int = rule(112, between(1, MAX_IMAGE_SIDE))
    # area ranges of the global and local crops
    global_scale: tuple[float, float] = rule((0.4, 1.0), each(between(0, 1, lo_open=True)), ordered())
    local_scale: tuple[float, float] = rule((0.05, 0.4), each(between(0, 1, lo_open=True)), ordered())


@dataclass(frozen=True)
class VideoConfig:
    # frames per clip and the frame stride inside a clip (DoRA's code: 8 frames 60 apart, 2 s of
    # its 30 fps walking video, a clip of 14 s; a route's frames are often already that far apart)
    clip_len: int = rule(8, at_least(1))
    clip_stride: int = rule(1, at_least(1))
    # the stride inside a clip as a time or a distance instead (0: off; at most one of the two,
    # with clip_stride left at 1), since frames do not say how far apart they are: 8 consecutive
    # frames span 0.44 s of a 16 Hz recording and 7 s at 1 Hz. Per traversal, the whole number of
    # frames (at least 1) nearest to it at the mean step of its train block (its duration, or
    # distance travelled, over its steps); a traversal without timestamps (positions) is an error
    clip_stride_s: float = rule(0.0, at_least(0))
    clip_stride_m: float = rule(0.0, at_least(0))
    # frames between the starts of two clips in the clip pool (DoRA's code starts a clip at
    # every frame)
    clip_spacing: int = rule(1, at_least(1))
    # dora: objects tracked per clip, one per randomly chosen attention head (DoRA: 3 of ViT-S's 6)
    dora_objects: int = rule(3, at_least(1))
    # dora: Sinkhorn-Knopp iterations and entropy epsilon that make the object prototypes claim
    # distinct patches (DoRA: 30 and 0.05)
    dora_sinkhorn_iters: int = rule(30, at_least(1))
    dora_sinkhorn_eps: float = rule(0.05, positive())
    # dora: area range of the clip-wide crop taken before the global and local crops, resized
    # to 300/224 of crops.global_size (DoRA: 300 px, (0.2, 1.0))
    dora_precrop_scale: tuple[float, float] = rule((0.2, 1.0), each(between(0, 1, lo_open=True)), ordered())

    def cross_check(self) -> str | None:
        """The rule that ties the clip strides together (``adapt.utils.fields.validate`` asks)."""
        if self.clip_stride_s and self.clip_stride_m:
            return f"clip_stride_s={self.clip_stride_s:g}, clip_stride_m={self.clip_stride_m:g}: set one of the two (0 is off)"
        if (self.clip_stride_s or self.clip_stride_m) and self.clip_stride != 1:
            which = "clip_stride_s" if self.clip_stride_s else "clip_stride_m"
            return f"clip_stride={self.clip_stride}: leave it at 1 when {which} sets the stride"
        return None


@dataclass(frozen=True)
class LowLightConfig:
    # low-light augmentation of the retrieval branch (gain * x ** gamma + noise on [0, 1] pixels)
    enabled: bool = False
    # probability per frame, gamma range (> 1 darkens), brightness gain range, Gaussian noise std
    prob: float = rule(0.5, between(0, 1))
    gamma: tuple[float, float] = rule((1.5, 3.0), each(positive()), ordered())
    gain: tuple[float, float] = rule((0.2, 0.6), each(positive()), ordered())
    noise: float = rule(0.03, at_least(0))


@dataclass(frozen=True)
class CacheConfig:
    # frozen-backbone patch-token cache for head training: memory | disk | none
    features: Literal["memory", "disk", "none"] = "memory"
    # folder of the disk token cache; auto is <user cache>/features (adapt.utils.paths.user_cache:
    # $ADAPT_CACHE, else $XDG_CACHE_HOME/adapt or ~/.cache/adapt)
    features_dir: str = "auto"
    # folder of the evaluation descriptor cache; auto is <user cache>/descriptors; empty
    # disables caching
    descriptors_dir: str = "auto"


@dataclass(frozen=True)
class RuntimeConfig:
    # auto | cpu | cuda: where training and evaluation run
    device: str = "auto"
    # training autocast: auto (bf16 where the device multiplies it natively: AMX or AVX512-BF16
    # CPUs, bf16-capable GPUs; fp32 elsewhere), bf16, fp16 (CUDA, with a grad scaler) or fp32
    precision: Literal["auto", "bf16", "fp16", "fp32"] = "auto"
    # data-loading worker processes of training (each prepares whole batches)
    num_workers: int = rule(0, at_least(0))
    # torch threads (and an export's runtime threads) of localisation (`adapt route localize`,
    # adapt.Localizer), set for each call and restored after it. 1: a robot's CPU is shared
    # with its other processes, and under that load one image took 26 ms on one thread and
    # 1096 ms on two of a 2-core CPU (issue 23; benchmarks/localize.py's loaded-CPU rows
    # check it); more threads pay only for batches on an idle machine
    localize_threads: int = rule(1, at_least(1))


@dataclass(frozen=True)
class SequenceConfig:
    # sequence matching along the route (adapt.evaluation.sequence), beside single-frame
    # matching: none | windowed (SeqSLAM: the best straight trajectory through the last
    # `length` query frames' similarities) | filter (a Bayes filter over map frames with a
    # motion model); evaluation reports both, named single-frame and sequence. filter by
    # measurement on the validation world (seed 501, generic ViT-S/16 + GeM, whole traversals):
    # R@1 0.83 / 0.91 on day_offset / late_afternoon against windowed L 10's 0.51 / 0.42 and
    # single frames' 0.38 / 0.24 (benchmarks/sequence_defaults.py; reports/bench/sequence.md
    # measures it on other data)
    method: Literal["none", "windowed", "filter"] = "filter"
    # query frames a windowed trajectory spans (the filter's memory is its belief)
    length: int = rule(10, at_least(1))
    # the robot's speed in map frames per query frame; 0 <= v_min (0: it may stand still)
    v_min: float = rule(0.8, at_least(0))
    v_max: float = rule(1.2, positive())
    # velocities sampled in [v_min, v_max] by the windowed method
    velocities: int = rule(5, at_least(1))
    # also match the route driven backwards
    reverse: bool = False
    # contrast normalisation of each similarity row: over the whole row (0, a z-score per query
    # frame, as the SeqSLAM anchor normalises) or a local window of contrast_window map
    # frames (OpenSeqSLAM's); on the validation world a 10-frame window, narrower than the
    # bump of a true match on densely sampled frames, cut single-frame-equivalent R@1 (L 1)
    # from 0.38 to 0.02
    contrast: bool = True
    contrast_window: int = rule(0, either(0, at_least(2)))
    # what contrast makes of a whole row: z (its z-scores) | rank (each map frame's rank as a
    # normal quantile: the same values whatever the spread of the row's cosines, which for weak
    # features crowd near 1 above a long tail of low ones and squeeze the top z-scores to ~1).
    # z is what benchmarks/sequence_defaults.py chose among; rank is not among its candidates yet
    scores: Literal["z", "rank"] = "z"
    # filter: likelihood exp(similarity / temperature) (of z-scores under contrast), and the
    # mass spread uniformly over the map each step so that it recovers after frames off the
    # route; 5.0 on the validation world (R@1 0.60 / 0.71 / 0.80 / 0.83 / 0.84 at 0.3 / 1 / 3 /
    # 5 / 8 on day_offset, 0.91 / 0.90 on late_afternoon at 5 / 8); more relocalise recovered
    # sooner from another street's frames (right again after 19 against 44 frames at 0.1) but lost R@1 (0.68)
    temperature: float = rule(5.0, positive())
    relocalise: float = rule(0.01, between(0, 1, hi_open=True))
    # filter: the temperature of the agreement of the frame just taken with the belief's top
    # map frame, which scales the scores a confidence threshold reads (never the ranking);
    # 0 leaves the plain posterior, which accepted 18 of 60 frames of another street inserted
    # into the validation world's streams at the 99 %-precision threshold (3: 6, 1: 1); 0.3
    # accepted none within 0.02 of the posterior's AUC-PR (0.780 / 0.899 on day_offset /
    # late_afternoon against 0.789 / 0.913), at a price: R@99%P 0.160 / 0.560 against 0.300 /
    # 0.910, fewer frames confident (benchmarks/sequence_defaults.py)
    agreement: float = rule(0.3, at_least(0))

    def cross_check(self) -> str | None:
        if self.v_min > self.v_max:
            return f"v_min={self.v_min:g} > v_max={self.v_max:g}: the velocity range is empty"
        return None


@dataclass(frozen=True)
class EvalConfig:
    # which temporal block of every traversal is evaluated: test | val | train | all
    split: Literal["test", "val", "train", "all"] = "test"
    # K values of Recall@K
    recall_ks: tuple[int, ...] = rule((1, 5, 10), nonempty(), each(between(1, MAX_RETRIEVED)))
    # images per forward pass during descriptor extraction
    batch_size: int = rule(32, at_least(1))
    # FAISS index: flat (exact inner product), ivf, hnsw or ivfpq for large maps
    index: Literal["flat", "ivf", "hnsw", "ivfpq"] = "flat"
    # inverted lists for ivf/ivfpq (capped by the database size)
    ivf_lists: int = rule(64, at_least(1))
    # cells probed per query for ivf/ivfpq
    ivf_probe: int = rule(8, at_least(1))
    # sub-quantisers of ivfpq (must divide the descriptor size)
    pq_m: int = rule(32, at_least(1))
    # precision of descriptor extraction: auto (as runtime.precision's), bf16, fp16 (CUDA) or fp32
    precision: Literal["auto", "bf16", "fp16", "fp32"] = "auto"
    # image-decoding worker processes of the extraction data loader
    num_workers: int = rule(0, at_least(0))
    # retrievals kept per query in the saved per-query results
    save_top_k: int = rule(10, between(0, MAX_RETRIEVED))
    # network evaluated after training: auto = teacher when only the backbone trains by
    # self-distillation (regime backbone, as DINO and DoRA evaluate their EMA teacher), student
    # otherwise (the student holds the trained head); teacher needs a regime with distillation
    network: Literal["auto", "student", "teacher"] = "auto"
    # torch.compile the backbone for extraction (inductor, weight freezing; 5-15 s of compiling
    # per model); no reliable gain on the 2-core CPU (reports/bench/compute.md), GPUs untested
    compile: bool = False
    # every N optimiser steps (and before the first, after the last), R@1 and R@5 of the network
    # eval.network names on the eval.split queries, into the run's monitor.jsonl: curves of
    # recall against training steps; 0 = off. Nothing is selected from it (choose schedules on a
    # validation world); each pass costs one evaluation without the descriptor cache
    monitor_every: int = rule(0, at_least(0))
    # sequence matching, reported beside the single-frame results
    sequence: SequenceConfig = field(default_factory=SequenceConfig)
    # precision that `adapt route map` calibrates the confidence threshold of its map to, on
    # the test blocks of the route's other recordings with ground truth
    calibrate_precision: float = rule(0.99, between(0, 1, lo_open=True))
    # R@1 a condition may lose before `adapt route adapt` keeps the parent version active
    gate_margin: float = rule(0.02, between(0, 1))


@dataclass(frozen=True)
class PretrainConfig:
    """``adapt pretrain`` only (train and eval ignore this section). Training itself reads
    train.*, optim.*, dino.*, crops.* and video.* (regime backbone, the distillation recipe)
    on every frame of every traversal under data.root, the corpus (data.splits must be
    [1, 0, 0]: pretraining holds nothing out of its corpus)."""

    # held-out validation world in data.format (neither corpus nor target), read with the
    # data.match/window/radius_m correspondence; required
    val_root: str = ""
    # its map traversal and the traversals localised against it, all frames of each
    val_database: str = "day"
    val_queries: tuple[str, ...] = rule(("day_offset", "night"), nonempty(), each(folder_name()))
    # evaluate the current EMA teacher every N optimiser steps (also before the first step and
    # after the last); 0 monitors only before the first and after the last
    monitor_every: int = rule(250, at_least(0))
    # parameter-free heads the teacher's features are monitored with: gem (GeM p=3, fixed,
    # the pooling of the demo's backbone rows) and/or cls (the CLS token DINO trains)
    monitor_heads: tuple[str, ...] = rule(("gem", "cls"), nonempty())
    # network input size (height, width) of the monitor's validation frames, in whole patches
    monitor_size: tuple[int, int] = rule((112, 112), each(between(1, MAX_IMAGE_SIDE)))
    # the teacher backbone, exported at the end as fp16 safetensors in the timm / DINO release
    # layout that model.weights loads; the model card goes beside it as <stem>.md
    export: str = "experiments/pretrain/generic_vits16.safetensors"
    # folder of the monitor and loss plots and their README.md
    report_dir: str = "reports/pretrain"


@dataclass(frozen=True)
class Config:
    # run name: results go to <out_dir>/<name>/; empty: <config file stem, else data.root's
    # folder>-<head>[-<regime>]-<6 hex of the resolved config>, so another config or override
    # never lands in the same run dir and an identical rerun (or --resume) does
    name: str = rule("", either("", folder_name()))
    # folder that holds run directories
    out_dir: str = "runs"
    # global seed for python, numpy and torch
    seed: int = rule(0, between(0, 2**32 - 1))
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    head: HeadConfig = field(default_factory=HeadConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    dino: DinoConfig = field(default_factory=DinoConfig)
    infonce: InfoNCEConfig = field(default_factory=InfoNCEConfig)
    crops: CropsConfig = field(default_factory=CropsConfig)
    video: VideoConfig = field(default_factory=VideoConfig)
    lowlight: LowLightConfig = field(default_factory=LowLightConfig)
    cache: CacheConfig = field(default_factory=CacheConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)

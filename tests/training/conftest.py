# the real pieces at toy sizes: 2-block ViT-S at 32 px, 4-cluster SALAD, 64-prototype DINO head
TINY_TRAIN = [
    "model.backbone=vit_small_patch16_224",
    "model.depth=2",
    "model.weights=none",
    "data.image_size=[32,32]",
    "data.radius_m=2.0",
    "eval.batch_size=16",
    "cache.descriptors_dir=",
    *(f"head.{h}.{k}" for h in ("salad", "crisalad") for k in ("clusters=4", "cluster_dim=8", "token_dim=16", "hidden=32")),
    "train.epochs=2",
    "optim.warmup_epochs=1",
    "train.batch_ret=4",
    "train.batch_dist=2",
    "infonce.pos_window=1",
    "video.clip_len=3",
    "crops.n_local=2",
    "crops.global_size=32",
    "crops.local_size=16",
    "dino.out_dim=64",
    "dino.hidden=64",
    "dino.bottleneck=32",
    "train.steps_per_epoch=3",
    "runtime.precision=fp32",
]


def train_args(root, out, name, *extra):
    return [f"data.root={root}", f"out_dir={out}", f"name={name}", *TINY_TRAIN, *extra]

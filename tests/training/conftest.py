# the real pieces at toy sizes: 2-block ViT-S at 32 px, 4-cluster SALAD, 64-prototype DINO head
TINY_TRAIN = [
    "model.backbone=vit_small_patch16_224", "model.depth=2", "model.weights=none",
    "data.image_size=[32,32]", "data.radius_m=2.0", "eval.batch_size=16", "eval.cache_dir=",
    "head.clusters=4", "head.cluster_dim=8", "head.token_dim=16", "head.hidden=32",
    "train.epochs=2", "train.warmup_epochs=1", "train.batch_ret=4", "train.batch_dist=2",
    "train.pos_window=1", "train.clip_len=3", "train.local_crops=2", "train.global_size=32",
    "train.local_size=16", "train.dino_out_dim=64", "train.dino_hidden=64", "train.dino_bottleneck=32",
    "train.steps_per_epoch=3", "train.precision=fp32",
]


def train_args(root, out, name, *extra):
    return [f"data.root={root}", f"out_dir={out}", f"name={name}", *TINY_TRAIN, *extra]

"""Networks and their weights: the timm ViT backbone returning the CLS token and the patch grid at
any input size (``backbone``), backbone + head = ``VPRModel`` (``vpr``), the DINO projection head
(``dino_head``), loading released and local checkpoints (``weights``) and the names users type for
them (``aliases``), an adapted ``model.pt`` that rebuilds itself (``portable``), the model
``adapt.load`` returns, with its own preprocessing (``adapted``), how a network runs at inference
(``inference``: the bf16 backbone copy, torch.compile), a cheap CPU
dropout (``dropout``) and the aggregation heads (``heads/``, each registering itself). Modules take
plain constructor arguments; ``adapt.commands.build`` maps a config to them. Layer 2, beside
``adapt.losses`` and ``adapt.deploy``: may import those and the layers below (``adapt.data``,
``adapt.augment``, ``adapt.synth``, ``adapt.utils``, ``adapt.errors``)."""

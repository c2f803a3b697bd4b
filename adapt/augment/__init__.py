"""Training augmentations, from frames to the crops each loss sees: DINO's multi-crop
(``multicrop``), its temporal variant over clips (``clips``), DoRA's clip-wide crops
(``dora_crops``) and the retrieval branch's low-light augmentation (``lowlight``). Plain arguments
only, no config. Layer 1, beside ``adapt.data`` and ``adapt.synth``: may import those (the frame
decoding of ``adapt.data.images``) and ``adapt.utils``, ``adapt.errors``."""

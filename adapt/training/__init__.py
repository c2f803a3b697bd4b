"""Training machinery below the commands: the stage loop (``loop``: ``StageRunner`` runs one
``TrainingRun`` of ``run``, whose loop settings are the plain ``LoopSettings`` of ``settings``,
and never sees a config), the self-distillation methods (``distill/``, each registering itself),
the student's inputs and the retrieval loss of a step (``step``), the training frames and per-epoch step
plans (``plan``), what each step sees (``batches``), precomputed schedules (``schedules``), the
EMA teacher (``ema``), DINO's gradient tweaks (``grads``), the student and which parts train
(``student``), exact-resume checkpoints (``checkpoint``), data parallelism under torchrun
(``distributed``), the frozen-backbone token cache (``feature_cache``) and monitoring while
training (``monitor``). ``adapt.commands.build.training_run`` assembles them into a run.
Layer 3, beside ``adapt.evaluation`` and ``adapt.visualization``: may import those and the layers
below (``adapt.models``, ``adapt.losses``, ``adapt.deploy``, ``adapt.data``, ``adapt.augment``,
``adapt.synth``, ``adapt.utils``, ``adapt.errors``), never the config."""

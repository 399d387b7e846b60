"""trainer: datasets out of the log (``export``, ``formats``), step-level evaluation
(``evaluate``), data quality, training (``train``: TRL + peft LoRA; ``scorers``: the offline
agents' CPU scorers), intent generation (``intents``) and the progressive model-in-the-loop
(``loop``; paper, section 3.4)."""

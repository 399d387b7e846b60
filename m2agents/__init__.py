"""Agents (interfaces in ``base``) and their backends: ``offline`` (the default; CPU, no
server), ``openai_backend`` (vLLM, SGLang or any OpenAI-compatible API), ``hf_backend``
(a local transformers model directory, optionally with a LoRA adapter).  ``qwen`` holds
the Qwen2.5-VL conventions the model backends share; prompts live in ``m2core/prompts``."""

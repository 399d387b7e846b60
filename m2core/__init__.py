"""m2core: the domain's vocabulary that every layer speaks, and nothing else of ours.

The one error hierarchy (``errors``), reading a TOML file (``configfile``), the action space
(``actions``), the Environment port and its observations (``environment``), the UI tree as
text (``uitree``), the three agents' ports and their answers, steps and usage (``agents``),
and the prompts (``prompts``).  It imports no other package of m2; every other package may
import it.
"""

"""Names and limits the core, the service and the worker share, each defined here once.

No imports, so any side reads them cheaply: the worker's command line takes its defaults from
here without loading the simulator (``import gpdmp`` itself still loads the numerical core).
"""

# The skill bundled in assets/skills/: what the service creates on migration and answers for
# requests that name no skill; what the worker's learning, main job and experiments use.
DEFAULT_SKILL = "ball-in-cup"

# Default cap on PoWER's exploration rollouts of one learning run (a job, `gpdmp-worker learn`,
# the experiments); the service refuses a job asking for more than MAX_JOB_ROLLOUTS.
MAX_ROLLOUTS = 400
MAX_JOB_ROLLOUTS = 10_000

# Estimators of a prediction: the global parametric model and the baselines (gpdmp.baselines).
METHODS = ("model", "lwr", "gpr", "nearest")
# Starting policies of a learning job: the model's prediction (with a method), the nearest
# stored primitive, or the skill's demonstration.
JOB_INITS = ("model", "nearest", "demonstration")

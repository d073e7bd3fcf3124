"""Names and limits the core, the service and the worker share, each defined here once.

Only ``typing`` is imported, so any side reads them cheaply: the worker's command line takes
its defaults from here without loading the simulator (``import gpdmp`` itself still loads the
numerical core).
"""

from typing import Literal, get_args

# The default skill, one of those bundled in assets/skills/ (which the service creates at
# start-up): what the service answers for requests that name no skill; what the worker's
# learning, main job and the paper's experiments use.
DEFAULT_SKILL = "ball-in-cup"

# Default cap on PoWER's exploration rollouts of one learning run (a job, `gpdmp-worker learn`,
# the experiments); the service refuses a job asking for more than MAX_JOB_ROLLOUTS.
MAX_ROLLOUTS = 400
MAX_JOB_ROLLOUTS = 10_000
# Learning seeds are [0, MAX_SEED): a job's seed, PoWER's generator, an environment's exploration
# stream (its other perturbation streams lie outside this range).
MAX_SEED = 2**32
# The paper's validity test: this many consecutive perturbed successes (the learner's stopping
# test; the trials `gpdmp-worker validate` runs per task by default).
N_VALIDITY = 10

# Estimators of a prediction: the global parametric model and the baselines (gpdmp.baselines).
# The Literal is the definition (type checkers cannot read a Literal built from a tuple).
Method = Literal["model", "lwr", "gpr", "nearest"]
METHODS: tuple[Method, ...] = get_args(Method)
# Starting policies of a learning job: the model's prediction (with a method), the nearest
# stored primitive, or the skill's demonstration.
JobInit = Literal["model", "nearest", "demonstration"]
JOB_INITS: tuple[JobInit, ...] = get_args(JobInit)
# What a submitted job may ask for: one of those, or "auto" (the default), which the service
# resolves at submit: the model when the skill has primitives, else the demonstration.
JobStart = Literal["auto", "model", "nearest", "demonstration"]
JOB_STARTS: tuple[JobStart, ...] = get_args(JobStart)
# A learning job's states (the moves between them: gpdmp.service.jobs.TRANSITIONS); the last
# four are ended: nothing leaves them.
JobStatus = Literal["queued", "running", "done", "failed", "dead", "cancelled"]
JOB_STATUSES: tuple[JobStatus, ...] = get_args(JobStatus)
ENDED_STATUSES: tuple[JobStatus, ...] = ("done", "failed", "dead", "cancelled")

# The scopes of an API token (what each grants: gpdmp.service.auth.GRANTS).
TokenScope = Literal["read", "worker", "write", "admin"]
SCOPES: tuple[TokenScope, ...] = get_args(TokenScope)
# Kinds of job: learn a primitive at a task, or validate a model version at a set of tasks on
# held-out draws (a campaign's step; gpdmp.service.campaigns).
JobKind = Literal["learn", "validate"]
JOB_KINDS: tuple[JobKind, ...] = get_args(JobKind)
# A campaign's plans (gpdmp.campaign.PLANS) and states; the last four are ended.
Plan = Literal["active", "grid", "fixed", "random"]
PLANS: tuple[Plan, ...] = get_args(Plan)
CampaignStatus = Literal["running", "done", "exhausted", "cancelled", "failed"]
CAMPAIGN_STATUSES: tuple[CampaignStatus, ...] = get_args(CampaignStatus)

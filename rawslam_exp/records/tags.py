"""The names of the MLflow record contract (DESIGN.md) and MLflow's request limits, shared by every
module that writes or reads records."""

# --- contract tag names ---------------------------------------------------------------------------------
TAG_ROLE = "rawslam.role"
TAG_STATUS = "rawslam.status"
TAG_REASON = "rawslam.failure_reason"
TAG_HASH = "rawslam.config_hash"
TAG_SWEEP = "rawslam.sweep"
TAG_CODE = "rawslam.code_version"
TAG_SCENE_DIGEST = "rawslam.scene_digest"
TAG_LPIPS_UNAVAILABLE = "rawslam.lpips_unavailable"
TAG_CHOICE_PREFIX = "rawslam.choice."
# Extra tags (not read by the report builders, there for people and for sync):
TAG_FAILED_SEEDS = "rawslam.failed_seeds"  # parent: comma-separated failed seeds
TAG_SUPERSEDED_BY = "rawslam.superseded_by"  # seed: a later record of the same seed replaced this one
TAG_NONFINITE = "rawslam.nonfinite_metrics"  # seed: metrics.json keys dropped as NaN/inf (absent, not faked)
TAG_TRUNCATED = "rawslam.truncated"  # params/tags shortened to MLflow's length limits
TAG_SOURCE = "rawslam.source"  # "outside" for log_outside_run
TAG_PARENT = "mlflow.parentRunId"
TAG_DESCRIPTION = "mlflow.note.content"  # the run description in the MLflow UI (why a run failed)
TAG_SWEEP_ID = "rawslam.sweep_id"  # one launch of a multirun (rawslam.sweep names the sweep definition)
TAG_OVERRIDES = "rawslam.overrides"  # the job's command-line overrides, a JSON list
TAG_REUSED_IN = "rawslam.reused_in"  # seed: comma-separated sweep ids of later launches that resumed over it

ROLE_SEED = "seed"
ROLE_CONFIG = "config"
STEP_PREFIX = "frame/"
SYSTEM_PREFIX = "system/"

# MLflow's request limits (mlflow.utils.validation), kept here so a long value never loses a record.
MAX_PARAMS_TAGS_PER_BATCH = 100
MAX_METRICS_PER_BATCH = 1000
MAX_PARAM_LEN = 6000
MAX_TAG_LEN = 8000

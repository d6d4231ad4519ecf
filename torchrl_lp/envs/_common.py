"""Error messages that several envs of this package share (the gymnasium engines and the TorchRL envs): one wording
per rule, each naming the env and the value it refused."""

NUM_WORKERS_ERR = "{factory}: num_workers must be an int >= 1, got {value!r}."
RENDER_MODE_ERR = "{env}: render_mode must be None or {modes}, got {value!r}."
STEP_BEFORE_RESET_ERR = "{env}: call reset() before step()."
CLOSED_ERR = "{env}: the env is closed."

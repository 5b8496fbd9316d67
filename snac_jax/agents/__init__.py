"""Agent factories: `make_*(config, obs_size, action_size) -> Agent(init, update, act)`."""

"""Built-in world files (TOML), resolved by name through :func:`drivers.sim.world.load_world`."""

"""hapticalign.sim_devices"""

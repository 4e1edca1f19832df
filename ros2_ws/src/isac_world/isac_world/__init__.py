"""The world node (isac_world.world_node): ground truth of the users and their reports."""

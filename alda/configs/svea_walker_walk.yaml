# SVEA on walker-walk: the task preset tasks/walker_walk.yaml with SVEA's keys
# (agents/svea.yaml, each with its source). The overlay needs a folder of images: give
# agent.overlay_images=PATH/TO/places365 (the paper's), or agent.augmentation=conv.
task_preset: walker_walk
agent_name: svea

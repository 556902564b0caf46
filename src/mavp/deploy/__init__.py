"""The deploy stage: what a trained run runs with, on the simulator (``mavp eval``) or a robot
(``mavp serve``): ``assemble`` chooses and builds the pose source its variant needs and gives the
runtime loop's config, one construction for both."""

# The paper's Ant maze on gymnasium-robotics AntMaze with a one-wall map (torchrl_mural.envs.robotics_tasks;
# docs/tasks.md). goal_distance is the maze distance in the paper's units; success below 5 (the appendix).
name: ant_maze
kind: task
task: ant_maze
max_episode_steps: 400
num_goal_examples: 150
classifier_keys: [observation]
distance_key: goal_distance
# AntMazeTask's options: the authors' motor gear (gymnasium's ant model has 150, which flips the ant under random
# torques; docs/tasks.md, "The Ant maze's actuators"). Runs made before this option existed ran at 150.
task_options:
  actuator_gear: 30.0

# The paper's Sawyer task on metaworld 3.1.1 (torchrl_mural.envs.metaworld_tasks; docs/tasks.md): fixed goal, the
# authors' observation, start and appendix success threshold. Success examples are made offline from goal states.
name: sawyer_pick
kind: task
task: sawyer_pick
max_episode_steps: 100
num_goal_examples: 150
classifier_keys: [observation]
distance_key: goal_distance

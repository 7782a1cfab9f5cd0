# paper: the reference study's grid at the method's budgets, with the seeds, experts,
# controls and cheap measurements its questions need.
# - Walker2d-v5 and Hopper-v5 experts: PPO, the method's recipe. Expert selection evaluates
#   every 25,000 steps with 5 episodes (RL Baselines3 Zoo's --eval-freq 25000,
#   --eval-episodes 5): 40, 20 and 80 evaluations.
# - Humanoid-v5 expert: SAC with RL Baselines3 Zoo's Humanoid-v3 settings (SB3's defaults,
#   10,000 warm-up steps) and its 2M-step budget, a deviation from the method's PPO recipe:
#   that recipe (the zoo's Humanoid-v4 PPO hyperparameters with VecNormalize, 5M steps) gave
#   a reference that falls after 131 of 1000 frames here (docs/results/paper/README.md).
# - Seeds 0-9 where the training claims rest (clean, dropout-zero and dropout-masked p=0.3 in
#   every env, the whole Walker2d-v5 500k follow-up), 0-2 elsewhere; the rescaled-dropout
#   control beside dropout-masked p=0.3 on Walker2d-v5; two more Walker2d-v5 experts
#   (training seeds 1 and 2) with clean, dropout-zero and dropout-masked p=0.3, seeds 0-4.
# - The dropout sweep over 10 corruption seeds (so that an exact permutation p can fall below
#   0.05), also at 60, 30 and 15 Hz cameras, and the real pose estimator's alignment (the
#   detect stage), on each env's expert reference.
name: paper
envs: [Walker2d-v5, Hopper-v5, Humanoid-v5]
experts:
  Walker2d-v5: {budget: 1000000, selection: {evaluations: 40}}
  Hopper-v5: {budget: 500000, selection: {evaluations: 20}}
  Humanoid-v5:
    algo: sac
    budget: 2000000
    selection: {evaluations: 80}
    sac: {learning_starts: 10000}
    deviation: >-
      SAC (RL Baselines3 Zoo's Humanoid-v3 settings and budget) instead of PPO: the
      method's PPO recipe gave a reference that falls after 131 of 1000 frames
reference: {length: 1000, seed: 0}
reward: {alpha: 5.0}
seeds: [0, 1, 2]
ppo: {n_steps: 1024, batch_size: 64, n_epochs: 10, learning_rate: 0.0003, gamma: 0.99,
      gae_lambda: 0.95, clip_range: 0.2, ent_coef: 0.0}
groups:
  - name: main
    budget: 200000
    conditions: [clean, jitter sigma=0.05, jitter sigma=0.1, dropout-hold p=0.1,
                 dropout-hold p=0.3, dropout-zero p=0.3, dropout-masked p=0.3,
                 bias-feet b=0.05, bias-feet b=0.1, dropout-rescaled p=0.3]
    condition_seeds:
      clean: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
      dropout-zero p=0.3: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
      dropout-masked p=0.3: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
      dropout-rescaled p=0.3: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    condition_envs:
      dropout-rescaled p=0.3: [Walker2d-v5]
  - name: arms
    budget: 200000
    envs: [Humanoid-v5]
    conditions: [bias-arms b=0.05, bias-arms b=0.1]
  - name: followup
    budget: 500000
    envs: [Walker2d-v5]
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    conditions: [clean, dropout-zero p=0.3, dropout-masked p=0.3, dropout-rescaled p=0.3]
  - name: expert1
    budget: 200000
    envs: [Walker2d-v5]
    expert_seed: 1
    seeds: [0, 1, 2, 3, 4]
    conditions: [clean, dropout-zero p=0.3, dropout-masked p=0.3]
  - name: expert2
    budget: 200000
    envs: [Walker2d-v5]
    expert_seed: 2
    seeds: [0, 1, 2, 3, 4]
    conditions: [clean, dropout-zero p=0.3, dropout-masked p=0.3]
evaluation: {seeds: [10000, 10001, 10002, 10003, 10004]}
sweep: {rules: [zero, masked, hold, rescaled], rates: [0.1, 0.2, 0.3, 0.5, 0.7],
        seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9], camera_rates: [60, 30, 15]}
detector: {width: 480, height: 480, fps: 30, mode: tracking}
videos: {enabled: true, width: 320, height: 320, fps: 30}
training: {checkpoint_every: 50000, log_every: 10000}
report:
  differences:
    - {a: dropout-masked, b: dropout-zero}
    - {a: dropout-zero, b: clean}
    - {a: dropout-rescaled, b: dropout-zero}
    - {a: dropout-masked, b: dropout-rescaled}

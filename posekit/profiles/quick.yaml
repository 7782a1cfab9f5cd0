# quick: the paper grid with budgets cut so the whole study fits in 45 minutes
# of wall time on a 2-core machine (measured wall time: docs/results/quick/README.md).
# Every env, condition, seed count of 2 (paper: 3), the sweep and the Walker2d follow-up keep
# their shape; experts train 5-25x shorter than the method's budgets and cells 10x shorter.
# Humanoid's expert uses RL Baselines3 Zoo's PPO hyperparameters for Humanoid-v4 (the zoo has
# no v5 entry) with its VecNormalize settings (`normalize: true`: observations and rewards,
# the rewards scaled by returns discounted with PPO's gamma, as the zoo does).
name: quick
envs: [Walker2d-v5, Hopper-v5, Humanoid-v5]
experts:
  Walker2d-v5: {budget: 200000}
  Hopper-v5: {budget: 100000}
  Humanoid-v5:
    budget: 200000
    normalize: true
    norm_reward: true
    ppo:
      n_steps: 512
      batch_size: 256
      gamma: 0.95
      learning_rate: 3.56987e-05
      ent_coef: 0.00238306
      clip_range: 0.3
      n_epochs: 5
      gae_lambda: 0.9
      max_grad_norm: 2.0
      vf_coef: 0.431892
      policy_kwargs: {log_std_init: -2, ortho_init: false, activation_fn: relu,
                      net_arch: {pi: [256, 256], vf: [256, 256]}}
reference: {length: 1000, seed: 0}
reward: {alpha: 5.0}
seeds: [0, 1]
ppo: {n_steps: 1024, batch_size: 64, n_epochs: 10, learning_rate: 0.0003, gamma: 0.99,
      gae_lambda: 0.95, clip_range: 0.2, ent_coef: 0.0}
groups:
  - name: main
    budget: 20000
    conditions: [clean, jitter sigma=0.05, jitter sigma=0.1, dropout-hold p=0.1,
                 dropout-hold p=0.3, dropout-zero p=0.3, dropout-masked p=0.3,
                 bias-feet b=0.05, bias-feet b=0.1]
  - name: arms
    budget: 20000
    envs: [Humanoid-v5]
    conditions: [bias-arms b=0.05, bias-arms b=0.1]
  - name: followup
    budget: 100000
    envs: [Walker2d-v5]
    conditions: [clean, dropout-zero p=0.3, dropout-masked p=0.3]
evaluation: {seeds: [10000, 10001, 10002, 10003, 10004]}
sweep: {rules: [zero, masked, hold], rates: [0.1, 0.2, 0.3, 0.5, 0.7], seeds: [0, 1, 2, 3, 4]}
videos: {enabled: true, width: 320, height: 320, fps: 30}
training: {checkpoint_every: 10000, log_every: 10000}
report:
  notice: >-
    Quick study: the reference study's grid with training budgets cut 5-25x (experts) and 5-10x
    (cells) and 2 seeds instead of 3. Its numbers show how the pipeline behaves at these
    budgets; they are not the reference study's results.

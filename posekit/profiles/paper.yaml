# paper: the reference study's grid (SPEC section 9) at SPEC budgets (section 6).
# Humanoid's expert uses RL Baselines3 Zoo's PPO hyperparameters for Humanoid-v4 (the zoo has
# no v5 entry) with its VecNormalize settings (`normalize: true`: observations and rewards,
# the rewards scaled by returns discounted with PPO's gamma, as the zoo does).
# Expert selection evaluates every 25,000 steps with 5 episodes, RL Baselines3 Zoo's defaults
# (--eval-freq 25000, --eval-episodes 5), in every env: 40, 20 and 200 evaluations. (Until
# 2026-12-17 it was 20 evaluations per run; the Walker2d expert so selected, at 800,768
# steps, gave a 354-frame reference: docs/results/paper/README.md.)
name: paper
envs: [Walker2d-v5, Hopper-v5, Humanoid-v5]
experts:
  Walker2d-v5: {budget: 1000000, selection: {evaluations: 40}}
  Hopper-v5: {budget: 500000, selection: {evaluations: 20}}
  Humanoid-v5:
    budget: 5000000
    selection: {evaluations: 200}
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
seeds: [0, 1, 2]
ppo: {n_steps: 1024, batch_size: 64, n_epochs: 10, learning_rate: 0.0003, gamma: 0.99,
      gae_lambda: 0.95, clip_range: 0.2, ent_coef: 0.0}
groups:
  - name: main
    budget: 200000
    conditions: [clean, jitter sigma=0.05, jitter sigma=0.1, dropout-hold p=0.1,
                 dropout-hold p=0.3, dropout-zero p=0.3, dropout-masked p=0.3,
                 bias-feet b=0.05, bias-feet b=0.1]
  - name: arms
    budget: 200000
    envs: [Humanoid-v5]
    conditions: [bias-arms b=0.05, bias-arms b=0.1]
  - name: followup
    budget: 500000
    envs: [Walker2d-v5]
    conditions: [clean, dropout-zero p=0.3, dropout-masked p=0.3]
evaluation: {seeds: [10000, 10001, 10002, 10003, 10004]}
sweep: {rules: [zero, masked, hold], rates: [0.1, 0.2, 0.3, 0.5, 0.7], seeds: [0, 1, 2, 3, 4]}
videos: {enabled: true, width: 320, height: 320, fps: 30}
training: {checkpoint_every: 50000, log_every: 10000}

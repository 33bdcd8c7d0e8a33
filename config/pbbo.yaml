# Laptop side: PbBO hyperparameters, the safe region, the session protocol.
# Every key is checked by the one config loader: an unknown key, a wrong type or a
# value out of range is an error naming the key path.
optimizer:
  theta: 8.0              # kernel inverse squared length scale, in kernel_space units (centre of the learned grid)
  kernel_space: unit      # unit: each safe range mapped to [0, 1]; raw: % and Nm (paper's theta 0.1)
  sigma_n: 0.1            # probit noise of the latent utility (paper; centre of the learned grid)
  kernel: rbf             # plain squared exponential; anchored: paper eq. 4, f = 0 at initial_profile (see docs/decisions)
  hyperparameters: evidence  # fixed: theta and sigma_n as above (paper); evidence: learned per vote on the grid below
  theta_factors: [0.25, 0.5, 1.0, 2.0]  # theta grid, multiples of theta
  sigma_factors: [1.0, 2.0, 4.0]        # sigma_n grid, multiples of sigma_n
  hyper_prior_sd: 1.0     # log-normal prior on both, natural-log units
  hyper_min_votes: 4      # configured values until this many GP votes
  beta0: 6.0              # beta_{0,0} for x_{t,0} (paper 2.5; tuned on the tuning wearers, see docs/decisions)
  beta1: 0.0              # beta_{0,1} for x_{t,1}: "relatively smaller"; 0 = the pure-exploitation incumbent
  gamma: 0.99             # beta_t = gamma^t beta_0 (paper)
  n_candidates: 2000
  f_s: 0.9                # share of candidates from the adaptive Gaussian omega_t (paper)
  adaptive_sampling: true # false = the paper's No-W / GP-UCB ablation
  adaptive_from_votes: 10 # a session from scratch proposes from uniform candidates (No-W's) until this many votes; 0: omega_t from the start (paper)
  candidate_mix: augment  # share: f_s of n_candidates from omega_t (paper); augment: n uniform + f_s*n
  softmax_temperature: 0.5
  softmax_normalize: true # paper: false (softmax of raw mu, collapses to one point)
  min_sampling_std: 0.05  # floor on omega_t's std, share of each range (paper: 0)
  out_of_bounds: resample # paper: clip
  include_observed: true
  min_pair_distance: 0.2  # x_{t,1} at least this RMS share of the ranges away from x_{t,0} (paper: 0)
  recommend: robust       # robust: max posterior mean once two votes support it | mean | lcb: max mean - kappa std | last: Algorithm 2 (paper)
  recommend_pool: candidates  # observed points | also this iteration's candidates
  recommend_kappa: 1.0     # lcb only
  support_radius: 0.05    # robust: a vote supports a point within this RMS share of the ranges
  prior_weighting: evidence  # speed-aware sessions: fixed: carried votes at their own noise; evidence: their weight chosen per vote
  prior_noise_factors: [1.0, 3.0, 10.0, 0.0]  # evidence: factors on the carried votes' noise (0: left out)
  prior_min_votes: 2      # evidence: the session's own GP votes (a no-preference counts 2) before the factor is chosen
  prior_drop_after: 14    # evidence: the carried votes are left out from this many own GP votes on (0: never)

safe_bounds:              # a in % of the gait cycle, b in Nm of interaction torque
  a1: [3, 25]
  b1: [0, 10]
  a2: [26, 48]
  b2: [-3, 5]
  a3: [50, 85]
  b3: [-15, -4]

initial_profile: [15, 5, 37, 1, 65, -9]   # the first proposal (and the kernel's anchor with kernel: anchored)

protocol:
  votes: 20
  validation_pairs: 5
  speeds_mps: [0.6, 1.0, 1.4]
  strides_per_trial: 10
  walking_budget_s: 900   # s of walking before a break (paper: 15 min; 0: no breaks)
  break_s: 300            # s of rest (paper: 5 min)
  walking_budget_per: wearer_day  # wearer_day: a session goes on from the wearer's walking today since their last
                                  # rest (a gap of break_s between sessions is a rest); session: each from 0
  accept_min_va: 0.5      # a session validated below this (0.5: below chance) is not written into the table
                          # unless confirmed: `exo wearer accept ID --confirm`
  speed_aware: true       # start each speed from the wearer's earlier finished sessions (pbbo/speed_prior.py); false: each from scratch (paper)
  speed_prior:
    noise_scale: 2.0      # a transported vote's probit noise, multiples of sigma_n
    speed_scale_mps: 0.4  # ... times (1 + |dv| / this)
    trend_shrink: 0.5     # share of the optimum-vs-speed slope used to extrapolate
  early_stop:             # a second, optional rule: the model's expected validation accuracy (pbbo/early_stop.py)
    when: never           # never | speed_aware | always
    min_votes: 6
    expected_va: 0.9      # stop once the model's expected validation accuracy is >= this ...
    patience: 2           # ... on this many votes in a row
  stopping:               # when the optimization votes end (pbbo/stopping.py); `votes` above is the maximum
    rule: settled         # settled: once the recommendation is settled; fixed: always `votes` (the paper)
    min_votes: 4          # settled: never before this many votes
    jnd_nm: 0.6           # settled: Nm, RMS over the gait cycle: a smaller change of the recommended curve is not a move
    settled_votes: 4      # settled: ... for this many votes
    p_beats: 0.7          # settled: and the model's P(recommendation beats the next candidate) at least this
    typical_votes: 13     # what "likely done in about N comparisons" says before the session knows better (tuning median)

# Every claim the study judges, and nothing else (torchrl_lp.study.claims loads and checks this file; the report judges
# each claim with its own test, torchrl_lp.study.report). Fixed before the runs it is judged on: the cliff rows were
# rerun with the tie-robust evaluation after this file was committed. A claim added later carries its own `added`.
#
# Per claim:
#   id           unique, stable (the report's anchor)
#   env          cliff | doom | grasp
#   source       paper (a claim of the paper, as it states it; `quote` gives its words and section) | extension (this
#                project's variant, metric or baseline, not a claim of the paper)
#   statement    the claim in a sentence
#   row          the row the claim is about (torchrl_lp.study.rows: a name under docs/runs/<env>/)
#   baseline     the row it is compared with (absent for every_seed_optimum)
#   test         permutation        one-sided exact permutation test of the mean of `metric` over seeds, row vs baseline
#                fisher_optimum     one-sided Fisher exact test of "seed within `optimum_tolerance` of the exact
#                                   optimum" counts, row vs baseline (envs with an exact optimum)
#                every_seed_optimum every seed of `row` within `optimum_tolerance` of the exact optimum (no p-value:
#                                   one seed outside refutes it)
#   metric       success (default: the worst-case tie-break exact success where the env has an exact model, else the
#                final greedy evaluation) | risky_success_fraction (the share of successes through the risk area)
#   alternative  greater (default) | less: the claimed direction of row against baseline
#   added        when the claim entered this file (UTC)
#   note         optional: what a reader should know about the claim's history
#
# Verdicts (per env, Holm's correction over the env's claims that have a p-value, at `alpha`): holds (significant in
# the claimed direction), refuted (significant in the other), not shown (neither), no test (the two rows learned the
# same greedy behaviour on every seed, or no seed of either row can be told from another).

alpha: 0.05
optimum_tolerance: 0.01

claims:
  # -- cliff (the seed-batched engine, Algorithm 1, epsilon 0.3, 20 seeds) ---------------------------------------------
  - id: cliff-qllp-vs-ql-ep1000
    env: cliff
    source: paper
    quote: "our methods (marked by LP) can converge stably to a high success rate (Section 5.2)"
    statement: "At gamma 1, QL-LP reaches a higher success rate than QL (1000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep1000
    baseline: ql_gamma1.0_eps0.3_ep1000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-qllp-vs-ql-ep10000
    env: cliff
    source: paper
    quote: "our methods (marked by LP) can converge stably to a high success rate (Section 5.2)"
    statement: "At gamma 1, QL-LP reaches a higher success rate than QL (10000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep10000
    baseline: ql_gamma1.0_eps0.3_ep10000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-qllp-vs-ql0.6-ep1000
    env: cliff
    source: paper
    quote: "Optimizing with expected discounted return can not achieve the highest success rate (Section 5.2; QL
      gamma 0.6 is the paper's discounted baseline in Fig. 9)"
    statement: "QL-LP at gamma 1 beats QL at gamma 0.6 (1000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep1000
    baseline: ql_gamma0.6_eps0.3_ep1000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-qllp-vs-ql0.6-ep10000
    env: cliff
    source: paper
    quote: "Optimizing with expected discounted return can not achieve the highest success rate (Section 5.2; Fig. 9)"
    statement: "QL-LP at gamma 1 beats QL at gamma 0.6 (10000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep10000
    baseline: ql_gamma0.6_eps0.3_ep10000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-qllp-vs-ql0.9-ep1000
    env: cliff
    source: paper
    quote: "In commonly-used hyperparameter settings, such as gamma = 0.9, the agent tends to follow the blue trajectory
      rather than the green one, although the green trajectory has a higher success rate (Section 1)"
    statement: "QL-LP at gamma 1 beats QL at gamma 0.9 (1000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep1000
    baseline: ql_gamma0.9_eps0.3_ep1000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-qllp-vs-ql0.9-ep10000
    env: cliff
    source: paper
    quote: "such as gamma = 0.9, the agent tends to follow the blue trajectory (Section 1)"
    statement: "QL-LP at gamma 1 beats QL at gamma 0.9 (10000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep10000
    baseline: ql_gamma0.9_eps0.3_ep10000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-qllp-vs-ql0.99-ep1000
    env: cliff
    source: extension
    statement: "QL-LP at gamma 1 beats QL at gamma 0.99, a discount the paper does not test (1000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep1000
    baseline: ql_gamma0.99_eps0.3_ep1000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-qllp-vs-ql0.99-ep10000
    env: cliff
    source: extension
    statement: "QL-LP at gamma 1 beats QL at gamma 0.99, a discount the paper does not test (10000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep10000
    baseline: ql_gamma0.99_eps0.3_ep10000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-mclp-vs-mc-ep1000
    env: cliff
    source: paper
    quote: "there high variance when using MC (gamma = 1.0) and QL (gamma = 1.0) to optimize success rate, while our
      methods (marked by LP) can converge stably to a high success rate (Section 5.2)"
    statement: "At gamma 1, MC-LP reaches a higher success rate than MC (1000 episodes)"
    row: mc_lp_gamma1.0_eps0.3_ep1000
    baseline: mc_gamma1.0_eps0.3_ep1000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-mclp-vs-mc-ep10000
    env: cliff
    source: paper
    quote: "while our methods (marked by LP) can converge stably to a high success rate (Section 5.2)"
    statement: "At gamma 1, MC-LP reaches a higher success rate than MC (10000 episodes)"
    row: mc_lp_gamma1.0_eps0.3_ep10000
    baseline: mc_gamma1.0_eps0.3_ep10000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-qllp-optimum-ep1000
    env: cliff
    source: paper
    quote: "the success rate of our method can be close to the highest (Section 5.2)"
    statement: "QL-LP reaches the optimum: every seed within 0.01 of the exact optimum (1000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep1000
    test: every_seed_optimum
    added: "2026-12-21T21:32Z"
  - id: cliff-qllp-optimum-ep10000
    env: cliff
    source: paper
    quote: "the success rate of our method can be close to the highest (Section 5.2)"
    statement: "QL-LP reaches the optimum: every seed within 0.01 of the exact optimum (10000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep10000
    test: every_seed_optimum
    added: "2026-12-21T21:32Z"
  - id: cliff-mclp-optimum-ep1000
    env: cliff
    source: paper
    quote: "the success rate of our method can be close to the highest (Section 5.2)"
    statement: "MC-LP reaches the optimum: every seed within 0.01 of the exact optimum (1000 episodes)"
    row: mc_lp_gamma1.0_eps0.3_ep1000
    test: every_seed_optimum
    added: "2026-12-21T21:32Z"
  - id: cliff-mclp-optimum-ep10000
    env: cliff
    source: paper
    quote: "the success rate of our method can be close to the highest (Section 5.2)"
    statement: "MC-LP reaches the optimum: every seed within 0.01 of the exact optimum (10000 episodes)"
    row: mc_lp_gamma1.0_eps0.3_ep10000
    test: every_seed_optimum
    added: "2026-12-21T21:32Z"
  - id: cliff-qllp-optimum-vs-ql-ep10000
    env: cliff
    source: paper
    quote: "the success rate of our method can be close to the highest (Section 5.2)"
    statement: "More QL-LP seeds than QL seeds (gamma 1) reach the optimum (10000 episodes)"
    row: ql_lp_gamma1.0_eps0.3_ep10000
    baseline: ql_gamma1.0_eps0.3_ep10000
    test: fisher_optimum
    added: "2026-12-21T21:32Z"
  - id: cliff-mclp-optimum-vs-mc-ep10000
    env: cliff
    source: paper
    quote: "the success rate of our method can be close to the highest (Section 5.2)"
    statement: "More MC-LP seeds than MC seeds (gamma 1) reach the optimum (10000 episodes)"
    row: mc_lp_gamma1.0_eps0.3_ep10000
    baseline: mc_gamma1.0_eps0.3_ep10000
    test: fisher_optimum
    added: "2026-12-21T21:32Z"
  - id: cliff-greedy-optimum-ep1000
    env: cliff
    source: extension
    statement: "QL-LP masking only loops of greedy actions reaches the optimum (1000 episodes)"
    row: ql_lp_greedy_gamma1.0_eps0.3_ep1000
    test: every_seed_optimum
    added: "2026-12-21T21:32Z"
    note: "The variant's 10000-episode row was first reported as reaching the optimum after the data were seen (the best
      of 6 epsilon/budget settings); both budgets are judged here at the study's epsilon for every claim, 0.3."
  - id: cliff-greedy-optimum-ep10000
    env: cliff
    source: extension
    statement: "QL-LP masking only loops of greedy actions reaches the optimum (10000 episodes)"
    row: ql_lp_greedy_gamma1.0_eps0.3_ep10000
    test: every_seed_optimum
    added: "2026-12-21T21:32Z"
    note: "First reported as 1.000 on 20 of 20 seeds by a lowest-index tie-break among Q-values 1e-15 apart."
  - id: cliff-qltime-vs-ql-ep10000
    env: cliff
    source: extension
    statement: "Time-aware QL at gamma 1 (a finite-horizon baseline) beats QL at gamma 1 (10000 episodes)"
    row: ql_time_gamma1.0_eps0.3_ep10000
    baseline: ql_gamma1.0_eps0.3_ep10000
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: cliff-mclp-decay-optimum-ep10000
    env: cliff
    source: extension
    statement: "MC-LP with epsilon decaying to 0 (learning rate 0.1) reaches the optimum (10000 episodes)"
    row: mc_lp_decay_lr0.1_gamma1.0_eps0.3_ep10000
    test: every_seed_optimum
    added: "2026-12-21T21:32Z"
    note: "Found by the search rows (recipes/study_cliff.py --rows search) after the main rows were seen."

  # -- doom (the recipe path, 5 seeds) ----------------------------------------------------------------------------------
  - id: doom-mclp-vs-mc
    env: doom
    source: paper
    quote: "while our methods (marked by LP) can converge stably to a high success rate (Section 5.2, Fig. 6 right)"
    statement: "At gamma 1, MC-LP reaches a higher success rate than MC"
    row: mc_lp_gamma1.0
    baseline: mc_gamma1.0
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: doom-mclp-vs-mc0.9
    env: doom
    source: paper
    quote: "Optimizing with expected discounted return can not achieve the highest success rate (Section 5.2)"
    statement: "MC-LP at gamma 1 beats MC at gamma 0.9"
    row: mc_lp_gamma1.0
    baseline: mc_gamma0.9
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: doom-mclp-route
    env: doom
    source: paper
    quote: "the policies trained by maximizing success rate with LP tend to be reliable and risk-averse. On the
      contrary, the policies trained by maximizing expected discounted return tend to be risk-seeking (Section 5.3)"
    statement: "MC-LP's successes pass through the monster's corridor less often than MC's at gamma 0.9"
    row: mc_lp_gamma1.0
    baseline: mc_gamma0.9
    test: permutation
    metric: risky_success_fraction
    alternative: less
    added: "2026-12-21T21:32Z"
  - id: doom-revisit-vs-mc
    env: doom
    source: extension
    statement: "MC-LP with a revisit metric (turning in place is no loop) beats MC at gamma 1"
    row: mc_lp_cellrevisits_gamma1.0
    baseline: mc_gamma1.0
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: doom-time-vs-mc
    env: doom
    source: extension
    statement: "Time-aware MC at gamma 1 (a finite-horizon baseline) beats MC at gamma 1"
    row: mc_time_gamma1.0
    baseline: mc_gamma1.0
    test: permutation
    added: "2026-12-21T21:32Z"

  # -- grasp (the recipe path, 5 seeds) ---------------------------------------------------------------------------------
  - id: grasp-ppolp-vs-ppo
    env: grasp
    source: paper
    quote: "PPO-LP with gamma = 1.0 has an obviously higher success rate than PPO optimized by expected discounted
      return with gamma = 0.7 and that with gamma = 1.0 (Section 5.2, Table 1)"
    statement: "PPO-LP (Eq. 11) at gamma 1 beats PPO at gamma 1"
    row: ppo_lp_eq11_gamma1.0
    baseline: ppo_gamma1.0
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: grasp-ppolp-vs-ppo0.7
    env: grasp
    source: paper
    quote: "PPO-LP with gamma = 1.0 has an obviously higher success rate than PPO optimized by expected discounted
      return with gamma = 0.7 (Section 5.2, Table 1)"
    statement: "PPO-LP (Eq. 11) at gamma 1 beats PPO at gamma 0.7"
    row: ppo_lp_eq11_gamma1.0
    baseline: ppo_gamma0.7
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: grasp-ppolp-route
    env: grasp
    source: paper
    quote: "the policies trained by maximizing success rate with LP tend to be reliable and risk-averse (Section 5.3)"
    statement: "PPO-LP's (Eq. 11) successes pass through the noisy area less often than PPO's at gamma 0.7"
    row: ppo_lp_eq11_gamma1.0
    baseline: ppo_gamma0.7
    test: permutation
    metric: risky_success_fraction
    alternative: less
    added: "2026-12-21T21:32Z"
  - id: grasp-masked-vs-ppo
    env: grasp
    source: extension
    statement: "PPO-LP with the masked critic at gamma 1 beats PPO at gamma 1"
    row: ppo_lp_maskedcritic_gamma1.0
    baseline: ppo_gamma1.0
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: grasp-masked-vs-ppo0.7
    env: grasp
    source: extension
    statement: "PPO-LP with the masked critic at gamma 1 beats PPO at gamma 0.7"
    row: ppo_lp_maskedcritic_gamma1.0
    baseline: ppo_gamma0.7
    test: permutation
    added: "2026-12-21T21:32Z"
  - id: grasp-time-vs-ppo
    env: grasp
    source: extension
    statement: "Time-aware PPO at gamma 1 (a finite-horizon baseline) beats PPO at gamma 1"
    row: ppo_time_gamma1.0
    baseline: ppo_gamma1.0
    test: permutation
    added: "2026-12-21T21:32Z"

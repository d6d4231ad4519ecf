# @package _global_
# PPO-LP on env=grasp: grasp_ppo's settings, with LP on the critic too (Fig. 4: the state value times phi).
defaults:
  - grasp_ppo
  - _self_
algo:
  # The critic regresses phi * return, so states inside loops are worth 0 and a step into a loop gets a negative
  # advantage. With the advantage mask alone (Eq. 11), loop steps get no gradient at all and the policy drifts into
  # loops: measured in state mode (2000 episodes), training success 0.05 -> 0.00 with the advantage mask alone,
  # 0.07 -> 0.16 with the critic's target masked too.
  mask_value_target: true

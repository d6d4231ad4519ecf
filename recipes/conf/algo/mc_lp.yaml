# Monte-Carlo control with Loop Penalty (MC-LP, Eq. 9): lr 0.01, epsilon drawn from [0, 0.5] per episode.
name: mc_lp
family: mc
loop_penalty: true
lr: 0.01
epsilon_low: 0.0
epsilon_high: 0.5
epochs: 1
minibatch_size: 0
update: episode_mean  # one SGD step per episode, each (state, action) by its mean error; Algorithm 1 literally: sequential

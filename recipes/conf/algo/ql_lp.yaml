# Q-learning with Loop Penalty (QL-LP, Eq. 10; the update rule of Algorithm 1 is `update: sequential`): lr and epsilon from the paper's Tables 2-3.
name: ql_lp
family: ql
loop_penalty: true
lr: 0.1
epsilon_low: 0.3
epsilon_high: 0.3
epochs: 1
minibatch_size: 0
update: episode_mean  # one SGD step per episode, each (state, action) by its mean error; Algorithm 1 literally: sequential
target_update_interval: 0

# Q-learning with Loop Penalty (QL-LP, Eq. 10, Algorithm 1): lr and epsilon from the paper's Tables 2-3.
name: ql_lp
family: ql
loop_penalty: true
lr: 0.1
epsilon_low: 0.3
epsilon_high: 0.3
epochs: 1
minibatch_size: 0
per_episode: true   # one update per episode, in turn (Algorithm 1)
target_update_interval: 0

# Monte-Carlo control: lr 0.01, epsilon drawn from [0, 0.5] per episode.
name: mc
family: mc
loop_penalty: false
lr: 0.01
epsilon_low: 0.0
epsilon_high: 0.5
epochs: 1
minibatch_size: 0
per_episode: true   # one update per episode, in turn (Algorithm 1)

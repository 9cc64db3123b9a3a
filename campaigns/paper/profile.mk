# The paper profile: what `make figures` builds by default.
# renders; the last VALIDATION_N are held out of every training (the held-out loss), and the VAE is chosen
# among VAE_CANDIDATES trainings (seeds 0, 1, ...) by its held-out loss
DATASET_N := 11000
VALIDATION_N := 1000
VAE_EPOCHS := 40
VAE_CANDIDATES := 2
# compared at the end of the KL warm-up (10 epochs of 10,000 images): in the README's robustness table the choice there
# keeps a passing model for every pair of consecutive seeds, and the build trains 50 epochs, not 80
VAE_SELECT_EPOCH := 10
BETAVAE_EPOCHS := 40
CAMPAIGNS := sim sim-rbf
# the conditions beyond the paper (campaigns/paper/beyond.toml) do not fit the paper build's budget:
# `make figures BEYOND=beyond` adds them (20 seeds x 8 conditions x 10,000 episodes; the README gives its cost)
BEYOND_DEFAULT := 

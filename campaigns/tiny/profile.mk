# `make figures PROFILE=tiny`: the whole DAG on the least data that exercises it (the tests run it).
# renders; the last VALIDATION_N are held out of every training (the held-out loss), and the VAE is chosen
# among VAE_CANDIDATES trainings (seeds 0, 1, ...) by its held-out loss
DATASET_N := 288
VALIDATION_N := 32
VAE_EPOCHS := 2
VAE_CANDIDATES := 2
VAE_SELECT_EPOCH := 1
BETAVAE_EPOCHS := 2
CAMPAIGNS := sim
# the conditions beyond the paper (campaigns/tiny/beyond.toml): exercised by the tests
BEYOND_DEFAULT := beyond

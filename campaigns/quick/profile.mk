# `make figures PROFILE=quick`: every figure and test at small scale, in a few minutes.
# renders; the last VALIDATION_N are held out of every training (the held-out loss), and the VAE is chosen
# among VAE_CANDIDATES trainings (seeds 0, 1, ...) by its held-out loss
DATASET_N := 4400
VALIDATION_N := 400
VAE_EPOCHS := 16
VAE_CANDIDATES := 1
BETAVAE_EPOCHS := 16
CAMPAIGNS := sim
# the conditions beyond the paper (campaigns/quick/beyond.toml) are left out of the quick build's few minutes:
# `make figures PROFILE=quick BEYOND=beyond` adds them (40 runs, about 15 minutes more on 2 cores)
BEYOND_DEFAULT :=

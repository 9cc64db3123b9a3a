# The paper profile: what `make figures` builds by default.
# renders; the last VALIDATION_N are held out of every training (the held-out loss), and the VAE is chosen
# among VAE_CANDIDATES trainings (seeds 0, 1, ...) by its held-out loss
DATASET_N := 11000
VALIDATION_N := 1000
VAE_EPOCHS := 20
VAE_CANDIDATES := 2
BETAVAE_EPOCHS := 40
CAMPAIGNS := sim sim-rbf

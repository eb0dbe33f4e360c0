name: tap
folder: tap

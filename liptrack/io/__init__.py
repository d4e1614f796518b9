"""Files in and out: footage, the track file, MPEG-4 .fap, animated USD / glTF / CSV."""

# distill data convert-nyu: NYU Depth V2 labelled .mat -> frame store (distill/data/convert/nyu.py)
# distill data convert-nyu mat=<nyu_depth_v2_labeled.mat> splits=<splits.mat> out=<store dir>
mat: ???              # nyu_depth_v2_labeled.mat (MATLAB v7.3 = HDF5)
splits: ???           # splits.mat (trainNdxs/testNdxs, 1-based), a YAML mapping or a text file
                      # of 1-based index lists; null: every frame in one sequence 'all'
out: ???              # the frame store folder to write
overwrite: false      # replace an existing store at out
name: nyu_depth_v2    # dataset name in dataset.yaml
sequences: null       # null: every split of the file (trainNdxs -> train, testNdxs -> test);
                      # or {out_name: split}, e.g. 'sequences={train: trainNdxs, val: testNdxs}'
                      #   (a split by its splits.mat name or as renamed: train, test)
val_limit: null       # e.g. 290 (the paper's validation size): adds split 'val' = the first
val_from: test        #   val_limit frames of sequence val_from
limit: null           # write at most this many frames per sequence (quick runs; rest counted)
tof_source: depths    # depths: no tof/conf, the target is gt (hybrid.gt_d_max = 10 m; direct
                      #   supervision) | rawDepths: also tof = raw Kinect depth (holes) + conf
camera:               # the standard NYU Kinect colour intrinsics at 640x480 (scaled if the
  width: 640          #   images have another size)
  height: 480
  fx: 518.857901
  fy: 519.469611
  cx: 325.582449
  cy: 253.736166
class_overrides: {}   # NYU name -> class (floor wall person furniture glass other ignore)
rgb_ext: .png         # .png (lossless) or .jpg

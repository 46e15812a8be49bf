%YAML:1.0
---
nb_camera: 2
camera_0:
   camera_matrix: !!opencv-matrix
      rows: 3
      cols: 3
      dt: d
      data: [ 1.6347579010409870e+03, 0., 9.1120945565208012e+02, 0.,
          2.1796518216728791e+03, 6.8746444871002518e+02, 0., 0., 0. ]
   distortion_vector: !!opencv-matrix
      rows: 1
      cols: 5
      dt: d
      data: [ 2.5323017269248131e-04, -2.9003924503832150e-03,
          -1.9955910570912636e-06, -4.6991430726665616e-05,
          7.3132125461440279e-03 ]
   distortion_type: 0
   camera_group: 0
   img_width: 1824
   img_height: 1376
   camera_pose_matrix: !!opencv-matrix
      rows: 4
      cols: 4
      dt: d
      data: [ 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0.,
          1. ]
camera_1:
   camera_matrix: !!opencv-matrix
      rows: 3
      cols: 3
      dt: d
      data: [ 1.5793760194666979e+03, 0., 9.1134515758181453e+02, 0.,
          2.1057331440518756e+03, 6.8728740496788134e+02, 0., 0., 0. ]
   distortion_vector: !!opencv-matrix
      rows: 1
      cols: 5
      dt: d
      data: [ -7.5006859335410825e-04, 2.8764037591176139e-03,
          -2.4887595318013504e-05, -1.6082026035602191e-05,
          -5.1149834059036866e-03 ]
   distortion_type: 0
   camera_group: 0
   img_width: 1824
   img_height: 1376
   camera_pose_matrix: !!opencv-matrix
      rows: 4
      cols: 4
      dt: d
      data: [ 9.9999999520107108e-01, 8.0258452201445170e-06,
          -9.7639354702132905e-05, -6.9994803821520257e-01,
          -8.0175822436371180e-06, 9.9999999638694237e-01,
          8.4627617304506924e-05, 9.9046963598936361e-06,
          9.7640033557517544e-05, -8.4626834066824503e-05,
          9.9999999165236131e-01, -4.4457733453972685e-04, 0., 0., 0.,
          1. ]

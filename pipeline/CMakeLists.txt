# pipeline/: the jobs over every module (`mirrorball unwrap`, `calibrate`,
# `merge`, `batch`).
mb_add_library(mb_pipeline
  SRCS calibrate_job.cc merge_job.cc unwrap_job.cc unwrap_report.cc unwrap_stages.cc batch.cc
       batch_manifest.cc
  PUBLIC_DEPS mb_core mb_calibrate mb_capture mb_mapgen
  PRIVATE_DEPS mb_capture nlohmann_json::nlohmann_json OpenSSL::Crypto Threads::Threads)

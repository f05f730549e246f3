# pipeline/: the jobs over every module, one per command that reads files and
# writes outputs (`mirrorball unwrap`, `calibrate`, `merge`, `batch`,
# `convert`, `validate`).
mb_add_library(mb_pipeline
  SRCS calibrate_job.cc convert_job.cc merge_job.cc unwrap_job.cc unwrap_report.cc unwrap_stages.cc
       render_job.cc validate_job.cc batch.cc batch_manifest.cc
  PUBLIC_DEPS mb_core mb_calibrate mb_capture mb_mapgen mb_synth mb_validate
  PRIVATE_DEPS OpenSSL::Crypto Threads::Threads)

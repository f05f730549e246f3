mb_add_benchmark(bench_geometry SRCS bench_geometry.cc DEPS mb_core)
mb_add_benchmark(bench_projection SRCS bench_projection.cc DEPS mb_mapgen)
mb_add_benchmark(bench_detect SRCS bench_detect.cc DEPS mb_capture)
mb_add_benchmark(bench_bracket SRCS bench_bracket.cc DEPS mb_capture)

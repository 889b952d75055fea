
# Every benchmarks/bench_*.cpp becomes one Google Benchmark binary of the same name.
file(GLOB _benches CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(src IN LISTS _benches)
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE excaplan_project_deps benchmark::benchmark excaplan_project_flags)
  target_compile_definitions(${name} PRIVATE EXCAPLAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endforeach()

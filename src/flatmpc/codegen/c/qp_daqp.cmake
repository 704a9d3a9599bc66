# DAQP, from its source distribution (daqp/src, daqp/include), each file compiled through
# a wrapper (daqp/fmpc_*.c) that takes its allocations from the static arena of
# src/flatmpc_qp_daqp.c (daqp/fmpc_daqp_heap.h): the library has no heap
file(GLOB DAQP_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/daqp/fmpc_*.c)
add_library(fmpc_daqp STATIC ${DAQP_SOURCES})
target_include_directories(fmpc_daqp PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/daqp/include)
target_link_libraries(fmpc_daqp PUBLIC m)

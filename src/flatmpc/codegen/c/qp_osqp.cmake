# OSQP's generated solver (embedded mode 2: vector and matrix updates)
file(GLOB OSQP_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/osqp/src/*.c)
add_library(fmpc_osqp STATIC ${OSQP_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/osqp/fmpc_workspace.c)
target_include_directories(fmpc_osqp PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/osqp
  ${CMAKE_CURRENT_SOURCE_DIR}/osqp/inc/public
  ${CMAKE_CURRENT_SOURCE_DIR}/osqp/inc/private)
target_link_libraries(fmpc_osqp PUBLIC m)

# Makefile - the exported controller (written by gpcgen export; do not edit).
#   make            lib@LIBRARY@.a and closed_loop (the example)
#   ./closed_loop > log.csv
# Plain make (no GNU extensions); needs only a C99 compiler and ar. CFLAGS comes after the
# strict flags (e.g. make CFLAGS="-O2 -fshort-enums"); LDFLAGS and LDLIBS go to the link of the
# example (e.g. make LDFLAGS="--specs=nosys.specs" for a bare-metal toolchain).
CC       = cc
AR       = ar
CFLAGS   = -O2
LDFLAGS  =
LDLIBS   =
STRICT   = @STRICT_FLAGS@
DEFINES  = @MAKE_DEFINES@
INCLUDES = -I. -Igpcgen -Imodel -Iexample
ALL_CFLAGS = $(STRICT) $(CFLAGS) $(DEFINES) $(INCLUDES)

LIB_SOURCES = @LIBRARY_SOURCES@
EXAMPLE_SOURCES = @EXAMPLE_SOURCES@
LIB_OBJECTS = $(LIB_SOURCES:.c=.o)
EXAMPLE_OBJECTS = $(EXAMPLE_SOURCES:.c=.o)
HEADERS = @HEADERS@

all: lib@LIBRARY@.a closed_loop

.SUFFIXES: .c .o
.c.o:
	$(CC) $(ALL_CFLAGS) -c $< -o $@

$(LIB_OBJECTS) $(EXAMPLE_OBJECTS): $(HEADERS)

lib@LIBRARY@.a: $(LIB_OBJECTS)
	$(AR) rcs $@ $(LIB_OBJECTS)

closed_loop: $(EXAMPLE_OBJECTS) lib@LIBRARY@.a
	$(CC) $(ALL_CFLAGS) $(LDFLAGS) $(EXAMPLE_OBJECTS) lib@LIBRARY@.a -lm $(LDLIBS) -o $@

clean:
	rm -f $(LIB_OBJECTS) $(EXAMPLE_OBJECTS) lib@LIBRARY@.a closed_loop
